"""Checkpoint and resume: SIGKILL at random points, resume, and end with exactly the numbers of
an uninterrupted run; half-written files never break a resume; a corrupted checkpoint is named."""

import json
import os
import signal
import subprocess
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
import tomli_w

from policysearch.cli import main
from policysearch.experiments import ExperimentConfig, Setting, load_run, resume, run

SETTINGS = (
    Setting(key="pg", task="ball-throw", initial_std=5.0, iterations=300, repetitions=3,
            optimizer_options={"learning_rate": 0.4, "baseline": "mean", "n_samples": 20}),
    Setting(key="pgpe", task="cart-pole", optimizer="pgpe", initial_std=1.0, iterations=60, repetitions=3, seed=2),
    Setting(key="reinforce", task="cart-pole", optimizer="reinforce", exploration_std=1.0, iterations=12, repetitions=2,
            optimizer_options={"n_episodes": 10}),
    Setting(key="cmaes", task="ball-throw", optimizer="cmaes", initial_std=5.0, iterations=150, repetitions=2),
    # reused transitions are large arrays: they live in checkpoints/arrays/, named by their content
    Setting(key="step-reps", task="cart-pole", optimizer="step-reps", exploration_std=1.0, iterations=8, repetitions=2,
            optimizer_options={"n_episodes": 20, "reuse_iterations": 2, "epsilon": 0.5}),
)
CONFIG = ExperimentConfig(name="killme", settings=SETTINGS)


def state_jobs(run_dir):
    return json.loads((run_dir / "checkpoints" / "state.json").read_text())["jobs"]


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    start = time.perf_counter()
    result = run(CONFIG, tmp_path_factory.mktemp("reference"), show_progress=False)
    return result, time.perf_counter() - start


def descendants(pid: int) -> list[int]:
    """PIDs of the live processes below ``pid`` (Linux /proc): children, their children, ..."""
    parents = {}
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # it ended meanwhile
            continue
        if fields[0] != "Z":
            parents[int(stat.parent.name)] = int(fields[1])
    found, frontier = [], [pid]
    while frontier:
        below = [child for child, parent in parents.items() if parent in frontier]
        found, frontier = found + below, below
    return found


def alive(pid: int) -> bool:
    """Running (a zombie waiting for its reaper counts as gone)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def cli(*args):
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    return subprocess.Popen([sys.executable, "-m", "policysearch.cli", *args, "--no-progress"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)


@pytest.mark.slow
def test_sigkill_at_random_points_then_resume_equals_an_uninterrupted_run(reference, tmp_path):
    ref, seconds = reference
    config_file = tmp_path / "killme.toml"
    config_file.write_text(tomli_w.dumps(CONFIG.to_dict()))
    rng = np.random.default_rng(12345)
    kills, lives, attempts = 0, 0, 0

    def check(run_dir):
        assert (run_dir / "metrics.csv").read_bytes() == (ref.run_dir / "metrics.csv").read_bytes()
        assert state_jobs(run_dir) == state_jobs(ref.run_dir)  # optimizer + RNG states, bit for bit
        assert not list((run_dir / "checkpoints").glob(".*.tmp"))

    out = tmp_path / "life0"
    while True:
        attempts += 1
        assert attempts < 60, f"only {kills} kills landed mid-run"
        dirs = list(out.glob("killme-*")) if out.exists() else []
        if dirs and not (dirs[0] / "config.toml").exists():  # killed before anything was written
            subprocess.run(["rm", "-rf", str(out)], check=True)
            dirs = []
        state_path = dirs[0] / "checkpoints" / "state.json" if dirs else None
        if state_path is not None and state_path.exists() and json.loads(state_path.read_text())["finished"]:
            # every iteration is done (a kill may still have cut the sorting or the report): finish, compare
            assert main(["resume", str(dirs[0]), "--no-progress"]) == 0
            check(dirs[0])
            if kills >= 6:
                break
            lives += 1
            out = tmp_path / f"life{lives}"
            continue
        proc = cli("resume", str(dirs[0])) if dirs else cli("run", "--config", str(config_file), "--output", str(out))
        time.sleep(rng.uniform(0.5, 1.0 + seconds))  # start-up is ~1 s, then anywhere in the run
        if proc.poll() is None:
            proc.send_signal(signal.SIGKILL)
            kills += bool(list(out.glob("killme-*/config.toml")))  # count the kills that hit a run directory
        proc.wait()
        assert proc.returncode in (0, -signal.SIGKILL), proc.stderr.read().decode()
    assert kills >= 6


def interrupted_copy(ref, tmp_path, settings_done=0.4):
    """A run directory as a kill would leave it: a mid-run checkpoint and extra metric rows past it."""
    import shutil

    partial = run(ExperimentConfig(name="killme", settings=tuple(
        replace(s, iterations=max(1, int(s.iterations * settings_done))) for s in SETTINGS
    )), tmp_path / "partial", show_progress=False)
    run_dir = tmp_path / "victim"
    shutil.copytree(ref.run_dir, run_dir)
    # the checkpoint of a shorter run is a mid-run checkpoint of this one, once 'done' is cleared
    state = json.loads((partial.run_dir / "checkpoints" / "state.json").read_text())
    for job in state["jobs"]:
        job["done"] = False
    state["finished"] = False
    rows = (partial.run_dir / "metrics.csv").read_bytes()
    state["metrics_bytes"] = len(rows)
    (run_dir / "checkpoints" / "state.json").write_text(json.dumps(state))
    shutil.copytree(partial.run_dir / "checkpoints" / "arrays", run_dir / "checkpoints" / "arrays", dirs_exist_ok=True)
    assert len(list((run_dir / "checkpoints" / "arrays").glob("*.npy"))) > 0  # the reused transitions
    (run_dir / "metrics.csv").write_bytes(rows + b"pg,0,119,2400,-17.2,-3.0,5.0\r\npgpe,1,2")  # rows past it, one cut
    return run_dir


@pytest.mark.slow
def test_rows_past_the_checkpoint_and_stale_temp_files_do_not_break_a_resume(reference, tmp_path):
    ref, _ = reference
    run_dir = interrupted_copy(ref, tmp_path)
    (run_dir / "checkpoints" / ".state.json.k2l3.tmp").write_bytes(b'{"version": 1, "jobs": [')  # a write cut short
    result = resume(run_dir, show_progress=False, backend="processes", workers=2)  # another backend is fine too
    assert (run_dir / "metrics.csv").read_bytes() == (ref.run_dir / "metrics.csv").read_bytes()
    assert state_jobs(run_dir) == state_jobs(ref.run_dir)
    assert not list((run_dir / "checkpoints").glob(".*.tmp"))
    np.testing.assert_array_equal(result.results["pg"].mean_return, ref.results["pg"].mean_return)
    # a finished run resumes to itself, and load_run reads what it left
    resume(run_dir, show_progress=False)
    assert (run_dir / "metrics.csv").read_bytes() == (ref.run_dir / "metrics.csv").read_bytes()
    loaded = load_run(run_dir)
    np.testing.assert_array_equal(loaded.results["cmaes"].max_return, ref.results["cmaes"].max_return)
    np.testing.assert_array_equal(loaded.results["pgpe"].final_means[2], ref.results["pgpe"].final_means[2])


def test_float_arrays_in_the_checkpoint_come_back_bit_for_bit(tmp_path):
    """Middling float64 arrays are base64 in state.json; small ones, other dtypes and lists stay text."""
    from policysearch.experiments.journal import BINARY_ARRAY, STATE_FILE, STATE_VERSION, _ArrayStore, read_state

    special = np.array([np.nan, np.inf, -np.inf, -0.0, 5e-324, 1 / 3, -1e308])
    matrix = np.concatenate([special, np.random.default_rng(0).normal(size=3 * 16 - special.size)]).reshape(3, 16)
    small = np.arange(BINARY_ARRAY - 1, dtype=float) / 7
    store = _ArrayStore(tmp_path / "checkpoints" / "arrays")
    state = {"version": STATE_VERSION, "jobs": [], "matrix": matrix, "transposed": matrix.T, "small": small,
             "single": np.arange(40, dtype=np.float32) / 7, "ints": np.arange(40)}
    text = json.dumps(state, default=store)
    assert text.count('"__float64__"') == 2  # the matrix and its (non-contiguous) transpose
    (tmp_path / "checkpoints").mkdir(exist_ok=True)
    (tmp_path / "checkpoints" / STATE_FILE).write_text(text)
    back = read_state(tmp_path)
    for key in ("matrix", "transposed"):
        assert back[key].shape == state[key].shape and back[key].dtype == np.float64 and back[key].flags.writeable
        assert back[key].tobytes() == np.ascontiguousarray(state[key]).tobytes()  # NaN, -0.0, subnormals too
    assert back["small"] == small.tolist() and back["ints"] == list(range(40))
    assert back["single"] == (np.arange(40, dtype=np.float32) / 7).tolist()


@pytest.mark.parametrize("damage", ["garbage", "truncated", "short-metrics", "wrong-setting", "bad-base64"])
def test_a_damaged_checkpoint_is_named_and_nothing_is_touched(reference, tmp_path, capsys, damage):
    ref, _ = reference
    run_dir = interrupted_copy(ref, tmp_path)
    path = run_dir / "checkpoints" / "state.json"
    if damage == "garbage":
        path.write_bytes(b"\x00\x17not json")
    elif damage == "truncated":
        path.write_bytes(path.read_bytes()[:200])
    elif damage == "short-metrics":
        (run_dir / "metrics.csv").write_bytes((run_dir / "metrics.csv").read_bytes()[:100])
    elif damage == "bad-base64":
        text = path.read_text()
        assert '"__float64__": "' in text  # CMA-ES's covariance, d = 10
        path.write_text(text.replace('"__float64__": "', '"__float64__": "*', 1))
    else:
        path.write_text(path.read_text().replace('"setting": "pgpe"', '"setting": "renamed"'))
    def files():
        return {p: p.read_bytes() for p in (run_dir / "checkpoints").rglob("*") if p.is_file()}

    before = files(), (run_dir / "metrics.csv").read_bytes()
    assert main(["resume", str(run_dir), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("policysearch: error:") and err.count("\n") == 1
    assert str(path) in err and ("delete" in err or "exactly as the run left it" in err)
    after = files(), (run_dir / "metrics.csv").read_bytes()
    assert after == before


def test_resume_of_something_that_is_not_a_run_directory(tmp_path, capsys):
    assert main(["resume", str(tmp_path), "--no-progress"]) == 2
    assert "is not a readable run directory" in capsys.readouterr().err


def test_ctrl_c_names_the_command_that_continues_the_run(reference, tmp_path):
    ref, seconds = reference
    config_file = tmp_path / "killme.toml"
    config_file.write_text(tomli_w.dumps(CONFIG.to_dict()))
    proc = cli("run", "--config", str(config_file), "--output", str(tmp_path / "runs"))
    deadline = time.time() + 60
    while not list((tmp_path / "runs").glob("killme-*/checkpoints/state.json")):  # wait for the first round
        assert time.time() < deadline and proc.poll() is None
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    (run_dir,) = (tmp_path / "runs").glob("killme-*")
    assert proc.returncode == 130
    assert f"continue with 'policysearch resume {run_dir}'" in err.decode()
    assert main(["resume", str(run_dir), "--no-progress"]) == 0
    assert (run_dir / "metrics.csv").read_bytes() == (ref.run_dir / "metrics.csv").read_bytes()


# ---- one writer per run directory ---------------------------------------------------------------
def test_a_second_writer_is_refused_while_the_first_holds_the_run_directory(reference, tmp_path, capsys):
    from policysearch.experiments.rundir import locked_run_dir

    ref, _ = reference
    run_dir = interrupted_copy(ref, tmp_path)
    before = (run_dir / "metrics.csv").read_bytes(), (run_dir / "checkpoints" / "state.json").read_bytes()
    with locked_run_dir(run_dir):  # as a concurrent resume would: another open file, another lock
        assert main(["resume", str(run_dir), "--no-progress"]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(run_dir) in err and f"(PID {os.getpid()})" in err
        assert main(["report", str(run_dir)]) == 2
        assert "being written by another policysearch process" in capsys.readouterr().err
    assert ((run_dir / "metrics.csv").read_bytes(), (run_dir / "checkpoints" / "state.json").read_bytes()) == before
    assert main(["resume", str(run_dir), "--no-progress"]) == 0  # released: the run finishes as uninterrupted
    assert (run_dir / "metrics.csv").read_bytes() == (ref.run_dir / "metrics.csv").read_bytes()


@pytest.mark.slow
def test_resume_while_the_run_is_alive_is_refused_and_a_killed_holder_releases_the_lock(reference, tmp_path, capsys):
    ref, _ = reference
    config_file = tmp_path / "killme.toml"
    config_file.write_text(tomli_w.dumps(CONFIG.to_dict()))
    proc = cli("run", "--config", str(config_file), "--output", str(tmp_path / "runs"))
    try:
        deadline = time.time() + 60
        while not list((tmp_path / "runs").glob("killme-*/checkpoints/state.json")):
            assert time.time() < deadline and proc.poll() is None
            time.sleep(0.02)
        expected = min(os.cpu_count() or 1, len(CONFIG.figures) + 2) if (os.cpu_count() or 1) > 1 else 0
        while len(workers := descendants(proc.pid)) < expected:
            assert time.time() < deadline and proc.poll() is None, workers  # the report's workers, started at once
            time.sleep(0.02)
        proc.send_signal(signal.SIGSTOP)  # alive and holding the lock, however busy the machine is
        (run_dir,) = (tmp_path / "runs").glob("killme-*")
        assert main(["resume", str(run_dir), "--no-progress"]) == 2
        assert f"{run_dir} is being written by another policysearch process (PID {proc.pid})" in capsys.readouterr().err
    finally:
        proc.kill()  # SIGKILL: the OS drops the lock with the process
        proc.wait()
    deadline = time.time() + 30
    while any(alive(pid) for pid in workers):  # they die with the run, not linger waiting for work
        assert time.time() < deadline, f"report workers {[p for p in workers if alive(p)]} outlived the killed run"
        time.sleep(0.05)
    assert main(["resume", str(run_dir), "--no-progress"]) == 0
    assert (run_dir / "metrics.csv").read_bytes() == (ref.run_dir / "metrics.csv").read_bytes()
    assert state_jobs(run_dir) == state_jobs(ref.run_dir)


@pytest.mark.slow
def test_two_concurrent_resumes_leave_the_uninterrupted_numbers(reference, tmp_path):
    ref, _ = reference
    run_dir = interrupted_copy(ref, tmp_path)
    procs = [cli("resume", str(run_dir)) for _ in range(2)]
    errors = [p.communicate(timeout=120)[1].decode() for p in procs]
    codes = sorted(p.returncode for p in procs)
    assert codes in ([0, 0], [0, 2])  # one after the other, or one refused; never both writing
    for code, err in zip([p.returncode for p in procs], errors):
        assert code == 0 or "is being written by another policysearch process" in err
    assert (run_dir / "metrics.csv").read_bytes() == (ref.run_dir / "metrics.csv").read_bytes()
    assert state_jobs(run_dir) == state_jobs(ref.run_dir)


def test_a_run_directory_of_version_0_1_still_resumes(reference, tmp_path):
    """0.1 wrote no [provenance] and gave step-based learners their action noise as initial_std."""
    import tomllib

    ref, _ = reference
    run_dir = interrupted_copy(ref, tmp_path)
    config = tomllib.loads((run_dir / "config.toml").read_text())
    del config["provenance"]
    for setting in config["settings"]:
        if "exploration_std" in setting:
            setting["initial_std"] = setting.pop("exploration_std")
    (run_dir / "config.toml").write_text(tomli_w.dumps(config))
    resume(run_dir, show_progress=False)
    assert (run_dir / "metrics.csv").read_bytes() == (ref.run_dir / "metrics.csv").read_bytes()
    assert load_run(run_dir).config.setting("reinforce").exploration_std == 1.0
