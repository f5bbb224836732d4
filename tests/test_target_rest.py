"""A target is kept once the rod is at rest (issue 34.2): near a fold the rod's slowest
mode takes seconds to die out, and a shape kept while it moves is one no grip pose holds
(seed 13's far 18 reached 0.44 px, drifted out and stalled at 6.1 px)."""

import math

import numpy as np
import pytest

from drake_rodservo.config.build import load_scenario, validate
from drake_rodservo.run.target import record_target
from drake_rodservo.sim.motion import RodNotAtRestError, SceneRun
from drake_rodservo.sim.scene import build_scene

# `rodservo benchmark --class far --seed 13`'s far 18 (docs/benchmark/default_atlas_seed13)
FAR_18_START = [0.46595793193560664, -0.15511855517451373, 90.0]
FAR_18_TARGET = [0.2825074261533517, -0.2649875169860765, 90.0]


def _far_18(camera: bool = False) -> SceneRun:
    s = load_scenario()
    s.robot.start = list(FAR_18_START)
    s.task.target = list(FAR_18_TARGET)
    return validate(s) if camera else s


def _shape(run: SceneRun) -> np.ndarray:
    return np.asarray(run.output("true_centerline"), dtype=float).reshape(-1, 2)


def _arrived(s) -> SceneRun:
    run = SceneRun.start(build_scene(s, with_camera=False))
    x, y, yaw = FAR_18_TARGET
    run.move_to([x, y, math.radians(yaw)][: s.robot.num_commands], speed=0.05)
    return run


@pytest.fixture(scope="module")
def arrived_far_18():
    return _far_18()


def test_a_rod_near_a_fold_is_held_until_it_rests(arrived_far_18):
    run = _arrived(arrived_far_18)
    held = run.settle_to_rest(1.0)
    assert held > 2.0  # the old 1 s settle kept the shape 10 mm short of its rest
    before = _shape(run)
    run.advance(5.0)
    assert np.linalg.norm(_shape(run) - before, axis=1).max() < 3e-4  # 0.3 mm in 5 s


def test_the_old_one_second_settle_kept_a_moving_rod(arrived_far_18):
    """What the fix is for: after 1 s the rod still goes on by millimetres."""
    run = _arrived(arrived_far_18)
    run.settle(1.0)
    before = _shape(run)
    run.advance(5.0)
    assert np.linalg.norm(_shape(run) - before, axis=1).max() > 5e-3


def test_a_rod_at_rest_is_held_exactly_the_duration_asked():
    """The default scene's rod rests at once: the settle is the old settle, state and all."""
    s = load_scenario()
    runs = [SceneRun.start(build_scene(s, with_camera=False)) for _ in range(2)]
    for run in runs:
        run.set_command(run.command + [0.01, 0.0])
    runs[0].settle(1.0)
    assert runs[1].settle_to_rest(1.0) == pytest.approx(1.0)
    a, b = (r.context.get_discrete_state() for r in runs)
    assert a.num_groups() == b.num_groups() > 0
    for i in range(a.num_groups()):
        assert np.array_equal(a.get_vector(i).value(), b.get_vector(i).value())


def test_a_rod_that_never_rests_is_named():
    s = load_scenario()
    run = SceneRun.start(build_scene(s, with_camera=False))
    run.set_command(run.command + [0.05, 0.0])  # a step: the rod moves for a while
    with pytest.raises(RodNotAtRestError, match="still moves .* does not come to rest"):
        run.settle_to_rest(0.25, tolerance_m=0.0, max_duration=0.5)


def test_record_target_keeps_the_shape_at_rest():
    target = record_target(_far_18(camera=True))
    assert target.settled_s > 2.0
    run = _arrived(_far_18())
    run.advance(15.0)  # long after any motion: the rod's rest at the target pose
    assert np.linalg.norm(_shape(run) - target.true_centerline, axis=1).max() < 1e-3
