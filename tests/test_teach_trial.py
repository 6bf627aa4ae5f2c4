"""Trying a skill: plan from the perceived object, observe at keyframes, monitor."""

from __future__ import annotations

import numpy as np
from _teach_fakes import FakeWorld

from keylfd import poses
from keylfd.monitor import Verdict
from keylfd.perception.features import CENTROID, YAW
from keylfd.teach.trial import try_skill


class FakeSkill:
    def __init__(self, n_keyframes=3):
        self.n = n_keyframes
        self.planned = []
        self.monitored = []

    def plan(self, object_pose, v_avg, dt, start_pose):
        self.planned.append((object_pose, start_pose))
        return type("Traj", (), {"keyframe_index": np.arange(self.n) * 10})()

    def monitor(self, observations):
        self.monitored.append(observations)
        ll = float(-np.abs(observations).sum())
        return Verdict(ll, -1e9, ll >= -1e9)


def test_try_plans_from_perceived_object_and_monitors_keyframe_features():
    world = FakeWorld()
    world.compliant = True
    skill = FakeSkill(3)
    result = try_skill(skill, world, world, world.perceive)
    obj, start = skill.planned[0]
    np.testing.assert_allclose(obj, world.box)
    np.testing.assert_allclose(poses.object_to_robot(obj, start), world.ee, atol=1e-12)
    assert not world.compliant  # the arm is held for execution
    obs = skill.monitored[0]
    assert obs.shape == (3, 43)
    # Centroid and yaw are relative to the first observation's box (as in the demonstrations).
    expected = np.array(world.perceive(world.capture().cloud).features, dtype=float)
    expected[CENTROID], expected[YAW] = 0.0, 0.0
    np.testing.assert_allclose(obs[0], expected, atol=1e-12)
    assert result.executed and result.success and result.n_missing == 0 and "success" in str(result)


def test_unobservable_keyframes_are_counted_missing():
    world = FakeWorld()
    skill = FakeSkill(4)
    calls = {"n": 0}

    def flaky(cloud, near=None):
        calls["n"] += 1
        world.fail_perception = calls["n"] in (3, 5)  # keyframes 1 and 3 (call 1 is before execution)
        try:
            return world.perceive(cloud, near)
        finally:
            world.fail_perception = False

    result = try_skill(skill, world, world, flaky)
    assert skill.monitored[0].shape == (2, 43) and result.n_missing == 2 and "2 of 4" in str(result)


def test_refused_trajectory_is_not_judged():
    world = FakeWorld()
    world.follow = lambda traj, on_keyframe=None, execute_unreachable=False: type(
        "R", (), {"executed": False, "observations": ()})()
    skill = FakeSkill(2)
    result = try_skill(skill, world, world, world.perceive)
    assert not result.executed and result.success is None and skill.monitored == []
    assert "out of reach" in str(result)
