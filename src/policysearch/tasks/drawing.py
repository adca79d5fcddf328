"""Offscreen matplotlib frames for the tasks' ``frames()`` videos (``policysearch render``).

One ``Figure`` with an Agg canvas per video (no pyplot, so no global figure state); a task draws
its artists once, updates them per frame and reads each frame back with ``rgb``. matplotlib is
imported inside the functions: importing a task stays free of it.
"""

from __future__ import annotations

import numpy as np

from policysearch._validation import check_int, check_positive

DPI = 100  # sizes are pixels; the dpi only converts them to matplotlib's inches and points


def canvas(width: int, height: int, points: np.ndarray, margin: float = 0.1):
    """``(fig, ax)``: a ``width`` x ``height`` pixel figure whose one axes fills it, without frame
    or ticks, showing every point of ``points (n, 2)`` (data units, e.g. m) at equal scale on both
    axes: the bounding box plus ``margin`` of its size on each side, widened on one axis to the
    frame's aspect ratio. Non-finite points are ignored."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    check_int("width", width, 2)
    check_int("height", height, 2)
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    points = points[np.all(np.isfinite(points), axis=1)]
    low, high = points.min(axis=0), points.max(axis=0)
    centre, span = (low + high) / 2, np.maximum(high - low, 1e-6) * (1 + 2 * margin)
    span = np.maximum(span, span[::-1] * np.array([width / height, height / width]))  # equal scale
    fig = Figure(figsize=(width / DPI, height / DPI), dpi=DPI)
    FigureCanvasAgg(fig)
    ax = fig.add_axes((0, 0, 1, 1))
    ax.set_axis_off()
    ax.set_xlim(centre[0] - span[0] / 2, centre[0] + span[0] / 2)
    ax.set_ylim(centre[1] - span[1] / 2, centre[1] + span[1] / 2)
    return fig, ax


def scale(height: int) -> float:
    """Line widths and marker sizes in points are given for a 480-pixel-high frame; times this."""
    return height / 480


def clock(ax, height: int):
    """The text artist in the top-left corner that shows the simulated time."""
    return ax.text(0.02, 0.97, "", transform=ax.transAxes, ha="left", va="top", color="0.3",
                   fontsize=14 * scale(height))


def rgb(fig) -> np.ndarray:
    """The figure drawn now, as a new ``(height, width, 3)`` uint8 RGB array."""
    fig.canvas.draw()
    return np.array(fig.canvas.buffer_rgba())[..., :3]


def frame_steps(duration: float, dt: float, fps: float):
    """``(t, i)`` for each video frame in simulated real time: ``t = k / fps`` s for
    ``k = 0 .. floor(duration fps)`` and ``i`` the simulation step nearest to it (steps are ``dt``
    s apart, the last at ``duration``)."""
    fps = check_positive("fps", fps)
    last = int(round(duration / dt))
    for k in range(int(np.floor(duration * fps + 1e-9)) + 1):
        t = k / fps
        yield t, min(int(round(t / dt)), last)
