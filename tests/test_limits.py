"""Motion limits: the whole-trajectory check every Robot applies before moving."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from keylfd.errors import KeylfdError
from keylfd.execution.limits import ARM_LIMITS, MotionLimitError, MotionLimits, check_motion
from keylfd.execution.trajectory import spline

DOWN = [0.0, 1.0, 0.0, 0.0]  # hand pointing down


def _line(dt=0.01, start=(0.45, 0.0, 0.25), end=(0.6, 0.1, 0.15)):
    kf = np.array([[*start, *DOWN], [*end, *DOWN]])
    return spline(kf, v_avg=0.05, dt=dt)  # 4.1 s, 416 samples at dt = 0.01


def _with(traj, positions=None, quaternions=None, times=None):
    return SimpleNamespace(times=traj.times if times is None else times,
                           positions=traj.positions if positions is None else positions,
                           quaternions=traj.quaternions if quaternions is None else quaternions,
                           keyframe_index=traj.keyframe_index, frame="robot")


def _brute_force_first_bad(t, p, limits):
    """Sample by sample with plain loops: the first index that breaks any limit, or None."""
    v_prev = np.zeros(3)
    for i in range(len(t)):
        r = np.linalg.norm(p[i] - np.array(limits.reach_centre))
        if r > limits.reach or not limits.z_range[0] <= p[i, 2] <= limits.z_range[1]:
            return i
        if i == 0:
            continue
        h = t[i] - t[i - 1]
        v = (p[i] - p[i - 1]) / h
        span = h if i == 1 else 0.5 * (h + t[i - 1] - t[i - 2])
        too_fast = np.linalg.norm(v) > limits.max_speed
        if too_fast or np.linalg.norm(v - v_prev) / span > limits.max_acceleration:
            return i
        v_prev = v
    return None


def test_a_planned_trajectory_passes():
    assert _line().n_samples > 400
    check_motion(_line())
    check_motion(_line(dt=0.001))


def test_limits_are_a_frozen_dataclass_under_franka_published_limits():
    with pytest.raises(AttributeError):
        ARM_LIMITS.max_speed = 5.0  # type: ignore[misc]
    assert ARM_LIMITS.max_speed <= 1.7 and ARM_LIMITS.max_acceleration <= 13.0
    assert ARM_LIMITS.max_angular_speed <= 2.5 and ARM_LIMITS.max_angular_acceleration <= 25.0
    assert issubclass(MotionLimitError, KeylfdError)


@pytest.mark.parametrize("row", [1, 57, 296, 300])
def test_a_one_sample_spike_is_named_at_its_row(row):
    traj = _line()
    p = traj.positions.copy()
    p[row, 2] += 0.15
    with pytest.raises(MotionLimitError, match=f"sample {row} ") as err:
        check_motion(_with(traj, p), where="spike.csv")
    assert err.value.sample == row and err.value.time == pytest.approx(traj.times[row])
    assert str(err.value).startswith("spike.csv: refused before moving")


@pytest.mark.parametrize("row,size", [(296, 0.2), (296, 1.0), (10, 0.02)])
def test_a_step_is_named_at_its_first_row(row, size):
    traj = _line()
    p = traj.positions.copy()
    p[row:, 0] += size
    with pytest.raises(MotionLimitError) as err:
        check_motion(_with(traj, p))
    assert err.value.sample == row


def test_workspace_reach_and_height():
    traj = _line()
    p = traj.positions.copy()
    p[200:, 2] = -0.2  # below the floor limit
    with pytest.raises(MotionLimitError, match="sample 200 .*outside the workspace"):
        check_motion(_with(traj, p), MotionLimits(max_speed=1e9, max_acceleration=1e12))
    far = _line(start=(0.9, 0.0, 0.5), end=(0.95, 0.0, 0.5))
    with pytest.raises(MotionLimitError, match="outside the workspace"):
        check_motion(far)


def test_angular_speed_and_acceleration():
    from scipy.spatial.transform import Rotation

    t = np.arange(101) * 0.01
    rot = Rotation.from_euler("z", 3.0 * t[:, None])  # 3 rad/s about the vertical
    traj = SimpleNamespace(times=t, positions=np.tile([0.5, 0.0, 0.3], (101, 1)),
                           quaternions=rot.as_quat(scalar_first=True), keyframe_index=np.array([0, 100]))
    with pytest.raises(MotionLimitError, match="sample 1 .*angular"):
        check_motion(traj)
    check_motion(traj, MotionLimits(max_angular_speed=3.5, max_angular_acceleration=400.0))


def test_agrees_with_a_brute_force_check_on_random_faults():
    rng = np.random.default_rng(3)
    base = _line()
    limits = MotionLimits()
    for _ in range(40):
        p = base.positions.copy()
        rows = rng.integers(1, len(p), size=rng.integers(1, 4))
        p[rows] += rng.normal(scale=rng.choice([0.001, 0.01, 0.2]), size=(len(rows), 3))
        expected = _brute_force_first_bad(base.times, p, limits)
        if expected is None:
            check_motion(_with(base, p), limits)
        else:
            with pytest.raises(MotionLimitError) as err:
                check_motion(_with(base, p), limits)
            assert err.value.sample == expected
