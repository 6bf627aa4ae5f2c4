import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from keylfd.execution import poses
from keylfd.errors import DataError, FormatError
from keylfd.execution.trajectory import Trajectory, spline


def keyframes():
    pos = np.array([[0.4, 0.0, 0.3], [0.5, 0.1, 0.2], [0.5, 0.1, 0.2], [0.6, -0.1, 0.25]])
    rot = Rotation.from_rotvec([[0, 3.0, 0], [0, 2.8, 0.3], [0.5, 2.2, 0.3], [0, 3.1, 0]])
    return np.hstack([pos, rot.as_quat(scalar_first=True)])


def test_passes_through_keyframes_with_zero_velocity_and_acceleration():
    kf = keyframes()
    dt = 0.005
    traj = spline(kf, v_avg=0.1, dt=dt, angular_speed=0.5)
    got = traj.keyframe_poses()
    d, a = poses.pose_error(got, kf)
    assert np.all(d < 1e-12) and np.all(a < 1e-7)
    v = np.gradient(traj.positions, dt, axis=0)
    acc = np.gradient(v, dt, axis=0)
    speed_scale = 0.1 * 15 / 8  # peak speed of a quintic segment is 15/8 of the average
    for idx in traj.keyframe_index:
        assert np.linalg.norm(v[idx]) < 0.02 * speed_scale
        assert np.linalg.norm(acc[idx]) < 0.05
    # Angular velocity vanishes at keyframes too.
    rots = Rotation.from_quat(traj.quaternions, scalar_first=True)
    omega = (rots[1:] * rots[:-1].inv()).magnitude() / dt
    for idx in traj.keyframe_index[1:-1]:
        assert omega[idx - 1] < 0.01 and omega[idx] < 0.01


def test_duration_follows_v_avg_or_angular_speed_and_samples_every_dt():
    kf = keyframes()
    dt = 0.01
    traj = spline(kf, v_avg=0.1, dt=dt, angular_speed=0.5)
    np.testing.assert_allclose(np.diff(traj.times), dt)
    dist, ang = poses.pose_error(kf[:-1], kf[1:])
    expected = np.maximum(dist / 0.1, ang / 0.5)
    seg = np.diff(traj.times[traj.keyframe_index])
    assert np.all(seg >= expected - 1e-9) and np.all(seg <= np.maximum(expected, dt) + dt)
    # Segment 1 -> 2 is a pure rotation: its time comes from the angular speed.
    assert dist[1] == 0 and seg[1] >= ang[1] / 0.5 - 1e-9
    np.testing.assert_allclose(np.linalg.norm(traj.quaternions, axis=1), 1, atol=1e-12)


def test_positions_are_straight_lines_between_keyframes():
    kf = keyframes()
    traj = spline(kf, v_avg=0.2, dt=0.01)
    i0, i1 = traj.keyframe_index[0], traj.keyframe_index[1]
    seg = traj.positions[i0:i1 + 1]
    direction = (kf[1, :3] - kf[0, :3]) / np.linalg.norm(kf[1, :3] - kf[0, :3])
    rel = seg - kf[0, :3]
    off_line = rel - np.outer(rel @ direction, direction)
    assert np.abs(off_line).max() < 1e-12


def test_single_keyframe_and_bad_arguments():
    t = spline(keyframes()[:1])
    assert t.n_samples == 1 and list(t.keyframe_index) == [0]
    with pytest.raises(DataError, match="v_avg"):
        spline(keyframes(), v_avg=0)
    with pytest.raises(DataError, match="dt"):
        spline(keyframes(), dt=float("nan"))


def test_csv_round_trip_and_errors(tmp_path):
    traj = spline(keyframes(), frame="object")
    path = traj.write_csv(tmp_path / "t.csv")
    lines = path.read_text().splitlines()
    assert lines[0] == "# frame: object"
    assert "t,x,y,z,qw,qx,qy,qz" in lines[:3]
    back = Trajectory.read_csv(path)
    assert back.frame == "object"
    np.testing.assert_allclose(back.poses(), traj.poses(), atol=1e-8)
    np.testing.assert_array_equal(back.keyframe_index, traj.keyframe_index)
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y,z,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n")
    with pytest.raises(FormatError, match="line 1"):
        Trajectory.read_csv(bad)
    bad.write_text("# frame: robot\nt,x,y,z,qw,qx,qy,qz\n0,0,0,0,1,0,0\n")
    with pytest.raises(FormatError, match="line 3"):
        Trajectory.read_csv(bad)


def test_in_robot_frame():
    traj = spline(keyframes(), frame="object")
    obj = np.array([0.5, 0.1, 0.0, np.cos(0.3), 0, 0, np.sin(0.3)])
    placed = traj.in_robot_frame(obj)
    assert placed.frame == "robot"
    d, a = poses.pose_error(placed.keyframe_poses(), poses.object_to_robot(obj, keyframes()))
    assert np.all(d < 1e-9) and np.all(a < 1e-7)


def test_sample_budget_is_checked_before_allocating(monkeypatch):
    import tracemalloc

    from keylfd.execution.trajectory import MAX_DURATION, MAX_SAMPLES, SampleBudgetError

    # Computed from the segment durations, not from arrays: 1e-9 rad/s would be ~1e15 samples.
    tracemalloc.start()
    expected = f"over the budget of {MAX_SAMPLES} samples; raise angular_speed"
    with pytest.raises(SampleBudgetError, match=expected) as err:
        spline(keyframes(), angular_speed=1e-9)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert err.value.parameter == "angular_speed" and peak < 10e6
    with pytest.raises(SampleBudgetError, match="raise v_avg or dt") as err:
        spline(keyframes(), v_avg=1e-7)
    assert err.value.parameter == "v_avg"
    with pytest.raises(SampleBudgetError, match="raise v_avg or dt"):
        spline(keyframes(), dt=1e-9)
    assert isinstance(err.value, DataError)
    # Just inside the budget is fine; the same path one sample over is not.
    ok = spline(keyframes()[:2], v_avg=1.0, dt=1e-3)
    assert ok.n_samples <= MAX_SAMPLES
    t = np.arange(MAX_SAMPLES + 1) * 1e-3
    with pytest.raises(SampleBudgetError, match="samples"):
        Trajectory(t, np.zeros((t.size, 3)), np.tile([1.0, 0, 0, 0], (t.size, 1)), [0])
    with pytest.raises(SampleBudgetError, match=f"over the budget of {MAX_DURATION:g} s"):
        Trajectory([0.0, 1e12], np.zeros((2, 3)), np.tile([1.0, 0, 0, 0], (2, 1)), [0, 1])


def test_csv_with_a_huge_time_or_size_is_refused(tmp_path, monkeypatch):
    from keylfd.execution import trajectory

    path = tmp_path / "long.csv"
    path.write_text("# frame: robot\nt,x,y,z,qw,qx,qy,qz\n0,0.5,0,0.2,1,0,0,0\n1e12,0.5,0,0.2,1,0,0,0\n")
    with pytest.raises(FormatError, match="long.csv: .*lasts 1e\\+12 s, over the budget"):
        Trajectory.read_csv(path)
    monkeypatch.setattr(trajectory, "MAX_CSV_BYTES", 40)
    with pytest.raises(FormatError, match="bytes, larger than a trajectory"):
        Trajectory.read_csv(path)
    monkeypatch.undo()
    path.write_bytes(b"# frame: robot\n\xff\xfe\x00")
    with pytest.raises(FormatError, match="not UTF-8"):
        Trajectory.read_csv(path)


def test_short_segments_are_slowed_to_the_arms_acceleration_limit():
    """Two keyframes 5 mm apart at 0.12 m/s would take 42 ms, a peak of ~16 m/s^2 for the quintic."""
    from keylfd.execution.limits import ARM_LIMITS, check_motion

    kf = np.array([[0.5, 0.0, 0.3, 1, 0, 0, 0], [0.505, 0.0, 0.3, 1, 0, 0, 0],
                   [0.505, 0.0, 0.3, 0.9998, 0, 0, 0.02], [0.6, 0.0, 0.3, 1, 0, 0, 0]], dtype=float)
    kf[:, 3:] /= np.linalg.norm(kf[:, 3:], axis=1, keepdims=True)
    traj = spline(kf, v_avg=0.12, dt=0.01, angular_speed=0.8)
    check_motion(traj)  # accepted as planned
    acc = np.abs(np.diff(traj.positions, n=2, axis=0)).max() / 0.01**2
    assert acc <= ARM_LIMITS.max_acceleration
    shortest = np.sqrt(10 / np.sqrt(3) * 0.005 / ARM_LIMITS.max_acceleration)
    assert traj.times[traj.keyframe_index[1]] >= shortest
