"""The report's figure files: the figures drawn side by side, the overview tiled from them.

Each figure of the config, and the overview's picture of a learned solution, is one work item.
Items run in the run's own worker pool when it has one (``--backend processes`` or ``ray``: the
workers are warm, and a Ray worker on another machine needs no access to the run directory, since
an item returns its files' bytes), else in a pool of up to the machine's cores made for the
report. Drawing a figure costs about half a second of matplotlib layout and rendering, which
made a serial report most of a short run's wall time (``reproduce hw5``: 750,000 rollouts in 0.2
s, six figures in seconds).

A pool of our own forks (instant) when the process runs no other thread, and spawns otherwise
(forking a process with threads can deadlock the child). A pool that breaks (a killed worker)
leaves its unfinished items to this process. A local run forks its report workers at its start
(``warm_pool``): they import matplotlib and scipy.stats while the run computes, and the overview
and summary.md are made in them too, so the run's own process never imports the plotting stack
(~2 s of a short run's critical path).
"""

from __future__ import annotations

import importlib
import io
import os
import signal
import threading
from collections.abc import Callable
from pathlib import Path

import numpy as np

from policysearch.experiments.backends import LocalBackend
from policysearch.experiments.figures import DPI, Figure, _pyplot, render_figure, render_solution
from policysearch.experiments.results import best_repetition, final_returns

SOLUTION = "solution"  # the item of the overview's spare panel
VIDEO = "video"  # the item of the config's video: (setting key, which, repetition, theta)
OVERVIEW = "overview"  # made from the figures' PNGs: (figures, panels, solution PNG or None)
SUMMARY = "summary"  # summary.md's text, of a run whose figures are written


def _draw(item: tuple):
    """One item, in whichever process runs it: a figure's ``(files, notes)``, the solution's PNG
    bytes, or the video's ``(file name, MP4 bytes)``."""
    kind, run, figure, formats = item
    if kind == SOLUTION:
        return render_solution(run)
    if kind == VIDEO:
        return _render_video(run, *figure)
    if kind == OVERVIEW:
        return overview_files(run, *figure, formats)
    if kind == SUMMARY:
        from policysearch.experiments.report import summary_markdown  # report imports this module

        return summary_markdown(run)
    return render_figure(run, figure, formats)


def _render_video(run, key: str, which: str, repetition: int, theta) -> tuple[str, bytes]:
    import tempfile

    from policysearch.experiments.registry import make_task
    from policysearch.rendering import render, video_path

    setting = run.results[key].setting
    name = video_path(".", key, which, repetition).name
    with tempfile.TemporaryDirectory() as folder:
        render(make_task(setting.task, setting.task_options), theta, Path(folder) / name)
        return name, (Path(folder) / name).read_bytes()


def draw_items(run, figures, formats, with_solution: bool) -> list[tuple]:
    """The report's work items: each figure, the overview's solution panel, the config's video."""
    items = [("figure", run, figure, formats) for figure in figures]
    if with_solution:
        items.append((SOLUTION, run, None, formats))
    spec = run.config.video
    if spec and run.results.get(spec["setting"]) is not None and run.results[spec["setting"]].final_means:
        key, which = spec["setting"], spec.get("which", "final")
        res = run.results[key]
        final = final_returns(res) if which == "final" else res.best_returns
        if final is not None and np.isfinite(final).any():  # a setting whose repetitions all diverged has no skill to show
            repetition = best_repetition(res, which)
            items.append((VIDEO, run, (key, which, repetition, run.policy(key, repetition, which)), formats))
    return items


def draw_all(items: list[tuple], backend=None, workers: int | None = None,
             done: Callable[[int, object], None] | None = None, pool=None) -> list:
    """Each item's result, in item order. ``done(i, result)`` is called as item ``i`` finishes
    (with a remote ``backend``: in order, once all have). ``pool``: a ``warm_pool`` to use (left
    open); else ``workers`` sets the size of a pool of our own (default: the machine's cores; 1
    draws in this process)."""
    done = done or (lambda i, result: None)
    if backend is not None and backend.workers > 1 and not isinstance(backend, LocalBackend):
        results = backend.map(_draw, items)
        for i, result in enumerate(results):
            done(i, result)
        return results
    n = min(len(items), workers or os.cpu_count() or 1)
    results: list = [None] * len(items)
    pending = list(range(len(items)))
    if pool is not None or n > 1:
        pending = _in_pool(items, n, results, done, pool)
    for i in pending:  # serial, or what a broken pool left
        results[i] = _draw(items[i])
        done(i, results[i])
    return results


def _can_fork() -> bool:
    import multiprocessing

    return "fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1


def _die_with(run: int) -> None:
    """End this worker when the run's process ``run`` ends: a SIGKILLed run cannot shut its pool
    down, and its workers would wait for work forever (a forked worker holds both ends of its task
    pipe)."""
    def watch() -> None:
        try:
            import select

            with open(os.pidfd_open(run), "rb", buffering=0) as handle:  # readable when the process ends (Linux)
                select.select([handle], [], [])
        except (AttributeError, OSError):  # no pidfd here: look once a second
            while _alive(run):
                threading.Event().wait(1.0)
        os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except (ProcessLookupError, PermissionError):  # gone, or someone else's process took the number
        return False
    return True


def _warm_worker(run: int) -> None:
    """A ``warm_pool`` worker's start: low priority (the run computes beside it), then the report's
    imports; Ctrl-C is the run's to handle (it closes the pool)."""
    _die_with(run)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        os.nice(10)
    except OSError:  # a platform without it: merely slower
        pass
    _pyplot()
    importlib.import_module("scipy.stats")  # summary.md's tests; the figures need only scipy.special


class WarmPool:
    """``n`` report workers forked from this process at a run's start (``warm_pool``); each
    imports matplotlib and scipy.stats at low priority while the run's loop computes.

    Forked, not spawned or served by multiprocessing's fork server: those re-import the main
    module in every worker, which re-runs a user's script that calls ``run`` without an
    ``if __name__ == "__main__":`` guard (a local run must not ask for one). Forking is safe only
    while no other thread runs, so ``warm_pool`` makes no pool otherwise.
    """

    def __init__(self, n: int) -> None:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor

        self._pool = ProcessPoolExecutor(n, mp_context=multiprocessing.get_context("fork"), initializer=_warm_worker,
                                         initargs=(os.getpid(),))
        self._pool.submit(int)  # forks all n workers now (a fork context starts them at the first task)

    def executor(self):
        """The ``ProcessPoolExecutor``."""
        return self._pool

    def close(self, wait: bool = True) -> None:
        """Shut the workers down; ``wait=False`` (an interrupted run) stops them at once."""
        if not wait:
            for process in list(getattr(self._pool, "_processes", {}).values()):  # mid-import workers need not finish
                process.terminate()
        self._pool.shutdown(wait=wait, cancel_futures=True)


def warm_pool(n: int) -> WarmPool | None:
    """``n`` report workers starting now (``WarmPool``), or None for ``n < 2`` or where forking is
    unavailable or unsafe (another thread runs): ``draw_all`` then makes its pool at report time."""
    return WarmPool(n) if n >= 2 and _can_fork() else None


def close_pool(pool: WarmPool | None, wait: bool = True) -> None:
    """``pool.close(wait)``, for a pool that may be None."""
    if pool is not None:
        pool.close(wait)


def _in_pool(items, n: int, results: list, done, pool=None) -> list[int]:
    """Items drawn by ``pool``, or by ``n`` processes of our own, into ``results``; returns the
    indices a broken pool left."""
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed
    from concurrent.futures.process import BrokenProcessPool

    pool = pool.executor() if pool is not None else None
    own = pool is None
    if own:
        method = "fork" if _can_fork() else "spawn"
        if method == "fork":  # what every item imports, imported once for all of them
            importlib.import_module("scipy.special")

            _pyplot()
        pool = ProcessPoolExecutor(n, mp_context=multiprocessing.get_context(method), initializer=_die_with,
                                   initargs=(os.getpid(),))
    left = set(range(len(items)))
    try:
        first = sorted(range(len(items)), key=lambda i: items[i][0] != VIDEO)  # the longest item starts first
        futures = {pool.submit(_draw, items[i]): i for i in first}
        for future in as_completed(futures):
            i = futures[future]
            results[i] = future.result()
            left.discard(i)
            done(i, results[i])
    except BrokenProcessPool:
        pass
    finally:
        if own:
            pool.shutdown(wait=True)
    return sorted(left)


def overview_files(run, figures: tuple[Figure, ...], panels: list[bytes], solution: bytes | None,
                   formats: tuple[str, ...] = ("png",)) -> dict[str, bytes]:
    """``{overview.<ext>: contents}``: the figures' PNGs (``panels``, in config order) three to a
    row, the learned solution's drawing in the first spare cell, under a title. Tiled from the
    pictures already drawn, so the overview costs no second drawing of any figure; in 8-bit RGBA
    throughout, as the PNGs store it (no float conversions: a third of the time)."""
    from PIL import Image

    tiles = [_rgba(data) for data in panels + ([solution] if solution is not None else [])]
    cols = min(3, len(tiles))
    width = max(t.shape[1] for t in tiles)
    rows = []
    for start in range(0, len(tiles), cols):
        row = tiles[start : start + cols]
        height = max(t.shape[0] for t in row)
        cells = [_padded(t, height, width) for t in row] + [_blank(height, width)] * (cols - len(row))
        rows.append(np.concatenate(cells, axis=1))
    bands = {f.band for f in figures}
    what = "95% confidence bands" if bands == {"ci95"} else "+-1 std bands, best and worst repetition (thin)"
    title = f"{run.config.name}: mean over repetitions, {what}"
    if any(run.results[k].n_diverged for f in figures for k in f.settings):
        title += "\nsettings with diverged repetitions: median and interquartile band, a diverged repetition counting as worst"
    picture = np.concatenate([_title_strip(title, cols * width)] + rows, axis=0)
    files = {}
    for ext in formats:
        buffer = io.BytesIO()
        if ext == "png":
            Image.fromarray(picture, "RGBA").save(buffer, format="png", dpi=(DPI, DPI))
        else:  # a vector format holds the picture as one image
            from matplotlib import image

            image.imsave(buffer, picture, format=ext, dpi=DPI)
        files[f"overview.{ext}"] = buffer.getvalue()
    return files


def _rgba(png: bytes) -> np.ndarray:
    """``(h, w, 4)`` uint8 pixels of a PNG."""
    from PIL import Image

    with Image.open(io.BytesIO(png)) as picture:
        return np.asarray(picture.convert("RGBA"))


def _blank(height: int, width: int) -> np.ndarray:
    return np.full((height, width, 4), 255, dtype=np.uint8)


def _padded(tile: np.ndarray, height: int, width: int) -> np.ndarray:
    """``tile (h, w, 4)`` uint8 as the top of a white RGBA ``(height, width)`` cell, centred across."""
    cell = _blank(height, width)
    h, w = tile.shape[:2]
    left = (width - w) // 2
    cell[:h, left : left + w] = tile
    return cell


def _title_strip(title: str, width: int) -> np.ndarray:
    """``(h, width, 4)`` uint8 RGBA picture of the overview's title, 0.3 in per line and 0.3 in margin."""
    lines = title.count("\n") + 1
    fig = _pyplot().figure(figsize=(width / DPI, 0.3 + 0.3 * lines), dpi=DPI)
    fig.text(0.5, 0.5, title, ha="center", va="center", fontsize=12)
    fig.canvas.draw()
    strip = np.array(fig.canvas.buffer_rgba(), dtype=np.uint8)
    _pyplot().close(fig)
    return _padded(strip[:, :width], strip.shape[0], width)
