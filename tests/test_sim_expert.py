"""Scripted experts: every skill is solvable from every pose; the paper's failure modes fail."""

from __future__ import annotations

import numpy as np
import pytest

from keylfd.execution import poses as P
from keylfd.sim import expert
from keylfd.sim.scenes import close_box, make_scene
from keylfd.sim.world import World
from keylfd.execution.trajectory import spline


def _world(name: str, pose: int, seed: int = 0, **options) -> World:
    return World(make_scene(name, pose, **options), seed=seed, camera=False)


def _run_keyframes(world: World, keyframes_object: np.ndarray, settle: float = 1.0):
    """Execute object-frame keyframes from the current pose (as the expert does) and judge."""
    expert.prepare_hand(world)
    placed = P.object_to_robot(world.object_pose(), keyframes_object)
    traj = spline(np.vstack([world.ee_pose(), placed]), v_avg=expert.SPEED, dt=0.01,
                  angular_speed=expert.ANGULAR_SPEED)
    report = world.follow(traj)
    expert.settle(world, settle)
    return world.outcome(), report


@pytest.mark.parametrize("skill", ["touch", "close_box", "pour"])
# Pose 1 of each skill by default; the other poses are the slow variants.
@pytest.mark.parametrize("pose", [1, *(pytest.param(p, marks=pytest.mark.slow) for p in (2, 3))])
def test_expert_succeeds_from_every_pose(skill, pose):
    world = _world(skill, pose, seed=pose)
    assert not world.outcome().success  # nothing is done at the start
    run = expert.run_expert(world)
    assert run.report.executed and run.report.reachable
    assert run.outcome.success, run.outcome.reason
    assert run.report.max_position_error < 0.05


@pytest.mark.parametrize("skill", ["touch", "close_box", "pour"])
def test_doing_nothing_fails(skill):
    world = _world(skill, 2, **({"n_beans": 12} if skill == "pour" else {}))
    expert.prepare_hand(world)
    expert.settle(world, 1.5)
    out = world.outcome()
    assert not out.success
    if skill == "close_box":
        assert out.quantities["lid_angle_deg"] > 100
    if skill == "pour":
        assert out.quantities["beans_in_cup"] == 12


@pytest.mark.parametrize("pose", [2, 3])
def test_close_box_without_clearance_catches_the_box(pose):
    world = _world("close_box", pose, seed=1)
    run = expert.run_expert(world, clearance=False)
    assert run.report.executed
    q = run.outcome.quantities
    assert not run.outcome.success
    # The fingers hit the back wall: the box is pushed across the table and tips on the way.
    assert q["box_shift_m"] > close_box.MAX_SHIFT or q["box_tilt_deg"] > close_box.MAX_TILT_DEG \
        or q["lid_angle_deg"] > close_box.CLOSED_DEG
    assert q["box_max_tilt_deg"] > 2.0


def test_close_box_push_too_short_lets_the_lid_fall_back_open():
    world = _world("close_box", 3, seed=2)
    full = expert.close_box_keyframes()
    # Behind the lid, then forward only 4 cm: the lid leaves its stop but not past vertical.
    short = full[:2].copy()
    nudge = short[1].copy()
    nudge[0] += 0.045
    keyframes = np.vstack([short, nudge, short[1], short[0]])
    out, report = _run_keyframes(world, keyframes, settle=1.5)
    assert report.executed
    assert not out.success
    assert out.quantities["lid_angle_deg"] > 100  # back on its stop
    assert out.quantities["box_shift_m"] < close_box.MAX_SHIFT


@pytest.mark.slow
def test_pour_tilted_only_30_degrees_keeps_the_beans_in_the_cup():
    world = _world("pour", 1, seed=3)
    run = expert.run_expert(world, tilt_deg=30.0)
    assert run.report.executed
    q = run.outcome.quantities
    assert not run.outcome.success
    assert q["beans_in_cup"] > 0.5 * q["beans_total"]


def test_pour_beside_the_bowl_spills():
    world = _world("pour", 3, seed=0, n_beans=20)
    run = expert.run_expert(world, back=0.25)
    assert run.report.executed
    q = run.outcome.quantities
    assert not run.outcome.success
    assert q["beans_spilled"] > 0.5 * q["beans_total"]


def test_touch_in_the_wrong_order_fails():
    world = _world("touch", 1)
    kf = expert.touch_keyframes()
    out, report = _run_keyframes(world, np.vstack([kf[3:], kf[:3]]), settle=0.2)
    assert report.executed
    assert not out.success and "blue block before the red" in out.reason


def test_same_seed_same_outcome():
    results = []
    for _ in range(2):
        run = expert.run_expert(_world("close_box", 2, seed=7))
        results.append((run.outcome.success, run.outcome.quantities, run.report.max_position_error))
    assert results[0] == results[1]


def test_expert_keyframes_are_object_frame_and_validated():
    from keylfd.errors import InvalidChoiceError

    for skill in ("touch", "close_box", "pour"):
        kf = expert.expert_keyframes(skill)
        assert kf.ndim == 2 and kf.shape[1] == 7
        np.testing.assert_allclose(np.linalg.norm(kf[:, 3:], axis=1), 1.0)
    with pytest.raises(InvalidChoiceError):
        expert.expert_keyframes("juggle")
    # Fingers point down for the box: tool z = -object z (before the forward pitch).
    down = P.rotation(expert.close_box_keyframes(pitch_deg=0.0)[0]).apply([0, 0, 1])
    np.testing.assert_allclose(down, [0, 0, -1], atol=1e-12)
