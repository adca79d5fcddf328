"""The robot-benchmarks preset ([RS10] Figs. 8-9): its settings, the quick version, the Jordan
networks' sizes and parameter counts, and the final-policy test with the theta = 0 baselines."""

import numpy as np

from policysearch.experiments import load_preset
from policysearch.experiments.config import quick_version
from policysearch.experiments.registry import make_task


def test_the_preset_and_its_quick_version():
    config = load_preset("robot-benchmarks")
    tasks = {s.key: s.task for s in config.settings}
    assert tasks == {"standing-pgpe": "biped-standing", "standing-reinforce": "biped-standing",
                     "grasping-pgpe": "object-grasping", "grasping-nes": "object-grasping"}
    standing = [s for s in config.settings if s.task == "biped-standing"]
    grasping = [s for s in config.settings if s.task == "object-grasping"]
    assert all(s.repetitions == 40 and s.episodes == 2000 for s in standing)  # [RS10]: 40 repetitions
    assert all(s.repetitions == 10 and s.episodes <= 20000 for s in grasping)  # 10, within 20,000 episodes
    assert config.setting("standing-pgpe").paired_seeds and not config.setting("grasping-pgpe").paired_seeds
    assert {s.optimizer for s in config.settings} == {"pgpe", "reinforce", "xnes"}
    assert config.final_test.method == "successes" and config.final_test.baselines
    assert set(config.final_test.stated) == set(tasks)
    assert [f.name for f in config.figures][:2] == ["fig8_standing", "fig9_grasping"]
    quick = quick_version(config)
    assert all(s.repetitions == 3 and s.iterations == 10 for s in quick.settings)
    assert quick.success == config.success and quick.final_test == config.final_test


def test_the_papers_controllers_and_their_parameter_counts():
    # [RS10]: Jordan networks 41-20-11 (standing) and 35-1-7 (grasping); with output feedback and
    # biases they have (41 + 11 + 1) 20 + (20 + 1) 11 = 1291 and (35 + 7 + 1) 1 + (1 + 1) 7 = 57
    standing, grasping = make_task("biped-standing", {}), make_task("object-grasping", {})
    for task, sizes, count in ((standing, (41, 20, 11), 1291), (grasping, (35, 1, 7), 57)):
        net = task.controller
        assert (net.n_inputs, net.n_hidden, net.n_outputs) == sizes and net.recurrent
        assert task.dim == net.n_params == count
        assert (task.observation_dim, task.action_dim) == (sizes[0], sizes[2])
    # theta = 0 is each task's baseline, and the final test scores it as the summary will
    (posture,) = standing.baselines().values()
    assert np.array_equal(posture, np.zeros(1291))
    assert standing.successes(posture[None])[0] == 0.5  # the constant posture stands through 5 of the 10 test pushes
    (start,) = grasping.baselines().values()
    assert grasping.successes(start[None])[0] == 0.0  # holding still lifts nothing
