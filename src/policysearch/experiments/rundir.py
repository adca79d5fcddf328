"""The run directory on disk: creation, atomic writes and the one-writer lock."""

from __future__ import annotations

import contextlib
import datetime as _dt
import json
import os
import subprocess
import tempfile
import warnings
from pathlib import Path

from policysearch.errors import PolicySearchError, TaskWarning

TASK_WARNINGS_FILE = "warnings.json"  # {kind: episodes} of the tasks' TaskWarnings, over run and resumes


def umask() -> int:
    """The process's file-creation mask (reading it means setting it: put straight back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so a reader sees the old or the new file, never half of one."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o666 & ~umask())  # mkstemp makes it private; results are ordinary files
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def provenance() -> dict:
    """What code made a run: the package version and, in a git checkout, the commit (and
    whether the work tree had uncommitted changes)."""
    from policysearch import __version__

    info = {"policysearch_version": __version__}
    source = Path(__file__).resolve().parent
    if "site-packages" in source.parts:  # an installed copy: a repository around it is not its source
        return info
    try:
        git = ["git", "-C", str(source)]
        commit = subprocess.run([*git, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=5)
        if commit.returncode == 0:
            info["git_commit"] = commit.stdout.strip()
            dirty = subprocess.run([*git, "status", "--porcelain", "--untracked-files=no"], capture_output=True,
                                   text=True, timeout=5)
            info["git_dirty"] = bool(dirty.stdout.strip())
    except (OSError, subprocess.SubprocessError):  # no git: the version alone
        pass
    return info


def config_toml(config) -> bytes:
    """``config.toml``: the experiment exactly as it runs, and the code that runs it."""
    import tomli_w

    return tomli_w.dumps({**config.to_dict(), "provenance": provenance()}).encode()


def make_run_dir(output: str | Path, name: str) -> Path:
    """Create ``output/<name>-<timestamp>`` and prove it is writable, before any computation."""
    stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
    base = Path(output)
    try:
        base.mkdir(parents=True, exist_ok=True)
        run_dir = base / f"{name}-{stamp}"
        suffix = 1
        while run_dir.exists():
            run_dir = base / f"{name}-{stamp}-{suffix}"
            suffix += 1
        (run_dir / "checkpoints").mkdir(parents=True)
        (run_dir / "figures").mkdir()
        probe = run_dir / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as exc:
        raise PolicySearchError(f"cannot write the output directory {str(base)!r}: {exc.strerror or exc}") from None
    return run_dir


LOCK_FILE = ".lock"
_HELD_LOCKS: set[int] = set()  # descriptors of the run-directory locks this process holds


def _drop_locks_in_child() -> None:
    """A forked child (a report worker) shares the parent's lock otherwise, and would hold it
    past a SIGKILL of the run, so that an immediate resume found the directory busy."""
    for fd in _HELD_LOCKS:
        try:
            os.close(fd)
        except OSError:
            pass
    _HELD_LOCKS.clear()


os.register_at_fork(after_in_child=_drop_locks_in_child)


def _try_lock(fd: int) -> bool:
    """Take an exclusive OS lock on ``fd`` without waiting; False if another process holds it."""
    import fcntl  # POSIX; flock locks the open file description, so worker processes do not share it

    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


@contextlib.contextmanager
def locked_run_dir(run_dir: Path):
    """Hold ``run_dir/.lock`` while writing the run directory: one writer at a time.

    An OS file lock, so it dies with its holder: a SIGKILLed run leaves no stale lock and
    can be resumed at once. A second writer gets a ``PolicySearchError`` naming the holder's PID.
    """
    path = Path(run_dir) / LOCK_FILE
    try:
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    except OSError as exc:
        raise PolicySearchError(f"cannot lock the run directory {str(run_dir)!r}: {exc.strerror or exc}") from None
    try:
        if not _try_lock(fd):
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "unknown"
            raise PolicySearchError(f"{run_dir} is being written by another policysearch process (PID {holder}); "
                                    "wait for it to finish, or stop it and then resume")
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        _HELD_LOCKS.add(fd)
        yield
    finally:
        _HELD_LOCKS.discard(fd)
        os.close(fd)  # closing the descriptor releases the lock


def read_task_warnings(run_dir: Path) -> dict[str, int]:
    """``{kind: episodes}`` of the task warnings a run (and its resumes) met; empty if none."""
    path = Path(run_dir) / TASK_WARNINGS_FILE
    return json.loads(path.read_text()) if path.exists() else {}


@contextlib.contextmanager
def counting_task_warnings(run_dir: Path):
    """Count the ``TaskWarning``s issued inside (by local evaluation, or re-issued from workers)
    into ``warnings.json``, shown once each at the end with its total; other warnings pass through."""
    counts: dict[tuple[type, str], int] = {}
    show = warnings.showwarning

    def count(message, category, filename, lineno, file=None, line=None):
        if isinstance(message, TaskWarning):
            key = (type(message), message.kind)
            counts[key] = counts.get(key, 0) + message.count
        else:
            show(message, category, filename, lineno, file, line)

    with warnings.catch_warnings():
        warnings.simplefilter("always", TaskWarning)
        warnings.showwarning = count
        try:
            yield counts
        finally:
            warnings.showwarning = show
            if counts:
                total = read_task_warnings(run_dir)
                for (_, kind), n in counts.items():
                    total[kind] = total.get(kind, 0) + n
                atomic_write(Path(run_dir) / TASK_WARNINGS_FILE, json.dumps(total, indent=1).encode())
    for (category, kind), n in counts.items():
        warnings.warn(category(kind, n), stacklevel=3)
