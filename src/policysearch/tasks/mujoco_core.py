"""What every MuJoCo task shares: loading a model once per process, batches of episodes through
``mujoco.rollout`` when the controls are known in advance, a lock-step loop for closed-loop
controllers, instability detection, and offscreen frames.

States are MuJoCo's ``mjSTATE_FULLPHYSICS`` vectors ``[time, qpos, qvel, act, ...]`` of size
``Simulation.nstate``; ``qpos_index``/``qvel_index`` name their columns. The models switch off
MuJoCo's auto-reset (``<flag autoreset="disable"/>``) so that an unstable episode shows as a
non-finite or exploding state instead of silently restarting from the initial pose;
``unstable(states)`` finds those rows and the tasks end them with their documented failure return.
"""

from __future__ import annotations

import logging
import os
import sys
import threading
import warnings
from functools import lru_cache
from pathlib import Path

import numpy as np

from policysearch.errors import PolicySearchError, TaskWarning

MODELS = Path(__file__).with_name("models")

# MuJoCo picks its OpenGL backend when it is imported; EGL renders offscreen with no display.
if sys.platform.startswith("linux"):
    os.environ.setdefault("MUJOCO_GL", "egl")


class ModelError(PolicySearchError, ValueError):
    """An MJCF file that is missing or that MuJoCo cannot compile; names the file and MuJoCo's message."""


class InstabilityWarning(TaskWarning):
    """Simulated episodes became unstable (non-finite or exploding state) and got the failure return."""


def model_file(name_or_path: str | os.PathLike) -> Path:
    """A shipped model by file name (``"ball_bouncing.xml"``) or any MJCF path."""
    path = Path(name_or_path)
    if not path.is_absolute() and not path.exists() and (MODELS / path).exists():
        path = MODELS / path
    return path.resolve()


def _log_mujoco_warning(message: str) -> None:
    logging.getLogger("policysearch.mujoco").debug("MuJoCo: %s", message)


@lru_cache(maxsize=None)
def _load(path: str, mtime_ns: int):
    import mujoco

    if mujoco.get_mju_user_warning() is None:
        # MuJoCo's own warnings go to logging, not to MUJOCO_LOG.TXT in the user's working directory;
        # the tasks report unstable episodes themselves (InstabilityWarning)
        mujoco.set_mju_user_warning(_log_mujoco_warning)

    try:
        return mujoco.MjModel.from_xml_path(path)
    except ValueError as exc:
        raise ModelError(f"MuJoCo could not load the model {path}: {str(exc).strip()}") from None


def load_model(path: str | os.PathLike):
    """The compiled ``MjModel`` of an MJCF file, compiled once per process (per file version).

    Raises ``ModelError`` naming the file for a missing file or MuJoCo's message for bad content.
    """
    path = model_file(path)
    if not path.is_file():
        raise ModelError(f"MJCF model file {path} does not exist (expected an MJCF .xml file)")
    return _load(str(path), path.stat().st_mtime_ns)


class Simulation:
    """One MuJoCo model and one ``MjData`` per thread, for batches of episodes.

    ``threads`` MuJoCo threads share a batch (``mujoco.rollout`` runs one thread per ``MjData``).
    Rows never interact, and MuJoCo is deterministic, so a row's trajectory depends only on its
    own initial state and controls: how the batch is split (threads, chunks, backends) changes
    no number.
    """

    def __init__(self, model_path: str | os.PathLike, threads: int = 1, chunk: int = 16) -> None:
        import mujoco

        if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 1:
            raise ValueError(f"threads must be a positive integer, got {threads!r}")
        self.model_path = model_file(model_path)
        self.model = load_model(self.model_path)
        self.threads = int(threads)
        self.chunk = max(int(chunk), self.threads)  # rows per rollout call: bounds the state array's memory
        self._spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
        self.nstate = mujoco.mj_stateSize(self.model, self._spec)
        self._local = threading.local()  # MjData are not shared between Python threads

    def __getstate__(self) -> dict:  # backends pickle tasks: the model is reloaded from its file there
        return {"model_path": str(self.model_path), "threads": self.threads, "chunk": self.chunk}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["model_path"], state["threads"], state["chunk"])

    @property
    def timestep(self) -> float:
        """Seconds per physics step."""
        return float(self.model.opt.timestep)

    @property
    def datas(self) -> list:
        if not hasattr(self._local, "datas"):
            import mujoco

            self._local.datas = [mujoco.MjData(self.model) for _ in range(self.threads)]
        return self._local.datas

    @property
    def pool(self):
        """This thread's ``mujoco.rollout.Rollout``, kept: a closed-loop episode calls it once per
        control step, and a new one per call (and its checks) cost as much as a few physics steps."""
        if not hasattr(self._local, "pool"):
            from mujoco import rollout

            self._local.pool = rollout.Rollout(nthread=self.threads if self.threads > 1 else 0)
        return self._local.pool

    def qpos_index(self, joint: str) -> int:
        """Column of a joint's first qpos entry in a state vector."""
        return 1 + int(self.model.jnt_qposadr[self._joint(joint)])

    def qvel_index(self, joint: str) -> int:
        """Column of a joint's first qvel entry in a state vector."""
        return 1 + self.model.nq + int(self.model.jnt_dofadr[self._joint(joint)])

    def _joint(self, name: str) -> int:
        import mujoco

        jid = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            raise ValueError(f"model {self.model_path.name} has no joint {name!r}")
        return jid

    def state(self, qpos=None, qvel=None, ctrl=None) -> np.ndarray:
        """A state vector ``(nstate,)``: the model's reference pose with ``qpos``/``qvel`` overridden,
        after ``mj_forward`` (so that it is a state the simulator could be in)."""
        import mujoco

        data = self.datas[0]
        mujoco.mj_resetData(self.model, data)
        if qpos is not None:
            data.qpos[:] = qpos
        if qvel is not None:
            data.qvel[:] = qvel
        if ctrl is not None:
            data.ctrl[:] = ctrl
        mujoco.mj_forward(self.model, data)
        out = np.empty(self.nstate)
        mujoco.mj_getState(self.model, data, out, self._spec)
        return out

    def rollout(self, initial_states: np.ndarray, controls: np.ndarray, sensors: bool = False):
        """Open-loop episodes in C: ``initial_states (N, nstate)``, ``controls (N, T, nu)`` ->
        states after each step ``(N, T, nstate)``; with ``sensors=True`` also the model's sensor
        readings after each step ``(N, T, nsensordata)``, as ``(states, sensordata)``."""
        import mujoco

        initial_states = np.ascontiguousarray(initial_states, dtype=float)
        controls = np.ascontiguousarray(controls, dtype=float)
        n, steps = controls.shape[:2]
        if initial_states.shape != (n, self.nstate) or controls.shape[2] != self.model.nu:
            raise ValueError(f"rollout needs initial_states ({n}, {self.nstate}) and controls (N, T, {self.model.nu}), "
                             f"got {initial_states.shape} and {controls.shape}")
        out = np.empty((n, steps, self.nstate))
        readings = np.empty((n, steps, self.model.nsensordata))  # rollout writes them whether asked or not
        models, datas, pool = [self.model] * min(n, self.chunk), self.datas, self.pool
        for lo in range(0, n, self.chunk):
            hi = min(n, lo + self.chunk)
            # shapes, dtypes and contiguity are checked above: MuJoCo's own checks are skipped
            pool.rollout(models[: hi - lo], datas, initial_states[lo:hi], controls[lo:hi],
                         control_spec=mujoco.mjtState.mjSTATE_CTRL.value, skip_checks=True, nstep=steps,
                         state=out[lo:hi], sensordata=readings[lo:hi])
        return (out, readings) if sensors else out

    def lockstep(self, initial_states: np.ndarray, controller, n_control: int, substeps: int = 1) -> np.ndarray:
        """Closed-loop episodes: ``controller(states (N, nstate), k) -> ctrl (N, nu)`` is called with
        the whole batch every ``substeps`` physics steps, ``n_control`` times; returns the states
        after each control period ``(N, n_control, nstate)``. Each period runs in C for the batch."""
        from mujoco import rollout

        states = np.ascontiguousarray(initial_states, dtype=float).copy()
        n = states.shape[0]
        out = np.empty((n, n_control, self.nstate))
        segment = np.empty((n, substeps, self.nstate))
        for k in range(n_control):
            ctrl = np.asarray(controller(states, k), dtype=float).reshape(n, 1, self.model.nu)
            rollout.rollout(self.model, self.datas, states, np.repeat(ctrl, substeps, axis=1), state=segment,
                            persistent_pool=self.threads > 1)
            states = out[:, k] = segment[:, -1]
        return out

    def raw_steps_per_second(self, initial_state: np.ndarray, ctrl: np.ndarray, nstep: int, episodes: int) -> float:
        """Plain ``mj_step(model, data, nstep)`` from ``initial_state`` with constant ``ctrl``, for
        speed comparisons on the same model (benchmarks/)."""
        import time

        import mujoco

        data = self.datas[0]
        start = time.perf_counter()
        for _ in range(episodes):
            mujoco.mj_setState(self.model, data, initial_state, self._spec)
            data.ctrl[:] = ctrl
            mujoco.mj_step(self.model, data, nstep)
        return episodes * nstep / (time.perf_counter() - start)


UNSTABLE_LIMIT = 1e6  # |qpos|, |qvel| beyond this (rad, m, rad/s, m/s) is no longer physics


def unstable(states: np.ndarray, limit: float = UNSTABLE_LIMIT) -> np.ndarray:
    """Rows ``(N,)`` of ``states (N, T, nstate)`` that became non-finite or beyond ``limit`` anywhere.

    MuJoCo flags accelerations over 1e10 ("Nan, Inf or huge value in QACC") but, with auto-reset
    off, integrates on; positions and velocities this large mean the episode has blown up.
    """
    physical = states[..., 1:].reshape(states.shape[0], -1)  # column 0 is the time
    with np.errstate(invalid="ignore"):
        return ~np.all(np.abs(physical) <= limit, axis=1)  # NaN compares False: unstable too


def warn_unstable(count: int, task: str) -> None:
    """One warning per batch that had unstable episodes (the run's summary counts them)."""
    if count:
        warnings.warn(InstabilityWarning(f"{task}: simulated episodes became unstable (non-finite or exploding "
                                         "state) and got the failure return", count), stacklevel=3)


def _offscreen_renderer(model, width: int, height: int):
    """``mujoco.Renderer``, on EGL when there is no display even if mujoco was imported (and chose
    GLFW) before this module could set ``MUJOCO_GL``."""
    import mujoco

    if sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        from mujoco.rendering.classic import gl_context

        if getattr(gl_context.GLContext, "__module__", "") == "mujoco.glfw":
            from mujoco.egl import GLContext as EGLContext

            chosen, gl_context.GLContext = gl_context.GLContext, EGLContext
            try:
                return mujoco.Renderer(model, height, width)
            finally:
                gl_context.GLContext = chosen
    return mujoco.Renderer(model, height, width)


class FrameRenderer:
    """Offscreen RGB frames of a model's states (``MUJOCO_GL=egl`` headless), drawn fast: no
    shadows and no multisampling (25-45 fps here on a software renderer instead of 2-3)."""

    def __init__(self, model_path, width: int = 640, height: int = 480, camera: str | int = -1) -> None:
        import mujoco

        model = mujoco.MjModel.from_xml_path(str(model_file(model_path)))  # its own copy: vis settings change
        model.vis.quality.offsamples = 0
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, width)
        model.vis.global_.offheight = max(model.vis.global_.offheight, height)
        self.model, self.camera = model, camera
        self.data = mujoco.MjData(model)
        self.renderer = _offscreen_renderer(model, width, height)

    def frame(self, state: np.ndarray) -> np.ndarray:
        """``(height, width, 3)`` uint8 of one full-physics state."""
        import mujoco

        mujoco.mj_setState(self.model, self.data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
        mujoco.mj_forward(self.model, self.data)
        self.renderer.update_scene(self.data, camera=self.camera)
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        return self.renderer.render().copy()

    def close(self) -> None:
        self.renderer.close()


class OffscreenRendering:
    """``render`` and ``close`` of the MuJoCo gymnasium environments: ``rgb_array`` frames (640 x 480,
    camera "side") of ``self._state``, the env's full-physics state, drawn by one ``FrameRenderer``
    made on first use. The env sets ``render_mode``, ``_state`` and ``_renderer = None``; the model
    is ``self.task.sim``'s unless the env overrides ``rendered_model``."""

    @property
    def rendered_model(self):
        return self.task.sim.model_path

    def render(self):
        if self.render_mode != "rgb_array" or self._state is None:
            return None
        if self._renderer is None:
            self._renderer = FrameRenderer(self.rendered_model, 640, 480, "side")
        return self._renderer.frame(self._state)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def state_frames(model_path, states: np.ndarray, timestep: float, *, width: int, height: int, fps: float,
                 camera: str | int = -1):
    """Frames ``(height, width, 3)`` uint8 of a state trajectory ``(T, nstate)`` sampled every
    ``timestep`` s, one per ``1/fps`` s of simulated time (the nearest state)."""
    from policysearch.tasks.drawing import frame_steps

    renderer = FrameRenderer(model_path, width, height, camera)
    try:
        for _, t in frame_steps((len(states) - 1) * timestep, timestep, fps):
            yield renderer.frame(states[t])
    finally:
        renderer.close()
