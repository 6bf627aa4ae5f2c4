"""The ``keylfd sim`` commands: render, expert, replay (in-process through keylfd.cli, one subprocess)."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np
import pytest

from keylfd.errors import FormatError
from keylfd.sim import expert
from keylfd.cli import sim as commands
from keylfd.execution.trajectory import Trajectory, spline


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="keylfd")
    commands.register(parser.add_subparsers(dest="command", required=True))
    return parser


def _run(argv: list[str], capsys) -> tuple[int, str, str]:
    from keylfd import cli

    code = cli.main(argv)
    out, err = capsys.readouterr()
    return code, out, err


def test_sim_is_registered_in_the_cli():
    from keylfd import cli

    assert "keylfd.cli.sim" in cli._PLUGINS
    args = _parser().parse_args(["sim", "expert", "--skill", "pour", "--pose", "3", "--seed", "4", "--json"])
    assert (args.skill, args.pose, args.seed, args.json) == ("pour", 3, 4, True)
    assert args.func is commands.cmd_expert


def test_bad_skill_and_pose_are_usage_errors(capsys):
    for argv in (["sim", "expert", "--skill", "juggle"], ["sim", "expert", "--skill", "pour", "--pose", "4"]):
        with pytest.raises(SystemExit) as err:
            _parser().parse_args(argv)
        assert err.value.code == 2
    assert "invalid choice" in capsys.readouterr().err


def test_expert_json(capsys):
    code, out, _ = _run(
        ["sim", "expert", "--skill", "close_box", "--pose", "2", "--seed", "1", "--json"], capsys
    )
    assert code == 0
    res = json.loads(out)
    assert res["success"] is True
    for key in ("lid_angle_deg", "box_tilt_deg", "box_shift_m"):
        assert key in res and key in res["quantities"]
    assert res["lid_angle_deg"] < 5
    assert res["tracking"]["executed"] is True and res["tracking"]["max_position_error"] < 0.05


def test_expert_text(capsys):
    code, out, _ = _run(["sim", "expert", "--skill", "touch", "--pose", "1"], capsys)
    assert code == 0
    assert "SUCCESS" in out and "tracking:" in out


def test_render_writes_rgb_and_depth_side_by_side(tmp_path, capsys):
    from PIL import Image

    path = tmp_path / "scene.png"
    code, out, _ = _run(["sim", "render", "--skill", "close_box", "--pose", "2", "-o", str(path)], capsys)
    assert code == 0 and "wrote" in out
    img = np.asarray(Image.open(path))
    assert img.shape == (480, 1280, 3)
    rgb, depth = img[:, :640], img[:, 640:]
    from keylfd.sim.scenes import make_scene
    from keylfd.sim.world import World

    world = World(make_scene("close_box", 2), seed=0)
    try:
        cap = world.capture()
    finally:
        world.close()
    np.testing.assert_array_equal(rgb, cap.rgb)  # the camera's picture of the same seed
    np.testing.assert_array_equal(depth, commands.false_colour(cap.depth))


def test_false_colour_marks_missing_depth_black():
    d = np.array([[1.0, np.nan], [1.2, 0.0]])
    img = commands.false_colour(d)
    assert img.shape == (2, 2, 3) and img.dtype == np.uint8
    assert (img[0, 1] == 0).all() and (img[1, 1] == 0).all()
    assert not np.array_equal(img[0, 0], img[1, 0])


@pytest.mark.parametrize("frame", ["object", "robot"])
def test_replay_of_an_expert_trajectory(tmp_path, capsys, frame):
    from keylfd.sim.scenes import make_scene
    from keylfd.sim.world import World

    from keylfd.execution import poses as P

    world = World(make_scene("touch", 2), seed=3, camera=False)  # the scene the command will build
    kf = expert.facing("touch", expert.touch_keyframes(), world.object_pose(), world.ee_pose())
    if frame == "robot":
        kf = P.object_to_robot(world.object_pose(), kf)
    traj = spline(kf, v_avg=0.15, dt=0.01, angular_speed=1.2, frame=frame)
    path = traj.write_csv(tmp_path / "traj.csv")
    code, out, _ = _run(
        ["sim", "replay", "--skill", "touch", "--pose", "2", "--seed", "3", str(path), "--json"], capsys
    )
    assert code == 0
    res = json.loads(out)
    assert res["tracking"]["executed"] is True, res
    assert res["success"] is True, res["reason"]
    assert (res["object_pose"] is None) == (frame == "robot")


def test_replay_perceived_object_pose(tmp_path, capsys):
    from keylfd.sim.scenes import make_scene
    from keylfd.sim.world import World

    world = World(make_scene("close_box", 3), seed=0, camera=False)
    kf = expert.facing("close_box", expert.close_box_keyframes(), world.object_pose(), world.ee_pose())
    traj = spline(kf, v_avg=0.15, dt=0.01, angular_speed=1.2, frame="object")
    path = traj.write_csv(tmp_path / "traj.csv")
    code, out, _ = _run(["sim", "replay", "--skill", "close_box", "--pose", "3", str(path), "--object-pose",
                         "perceived", "--json"], capsys)
    assert code == 0
    res = json.loads(out)
    # The perceived box (yaw ~41 deg, inside perception's half-turn range) places the expert as the true
    # pose does.
    assert res["pose_source"] == "perceived"
    np.testing.assert_allclose(res["object_pose"][:3], world.object_pose()[:3], atol=0.01)
    assert res["success"] is True, res["reason"]


def test_bad_trajectory_file_names_file_and_line(tmp_path, capsys):
    path = tmp_path / "bad.csv"
    path.write_text("# frame: object\nt,x,y,z,qw,qx,qy,qz\n0,0,0,0,1,0,0,0\n0.1,0,0,zero,1,0,0,0\n")
    with pytest.raises(FormatError) as err:
        Trajectory.read_csv(path)
    assert str(path) in str(err.value) and "line 4" in str(err.value)
    code, _, errout = _run(["sim", "replay", "--skill", "close_box", str(path)], capsys)
    assert code == 2
    assert "bad.csv" in errout and "line 4" in errout and errout.count("\n") == 1


def test_help_in_a_subprocess():
    res = subprocess.run([sys.executable, "-m", "keylfd.cli", "sim", "replay", "--help"], capture_output=True,
                         text=True, timeout=600)
    assert res.returncode == 0
    assert "--object-pose" in res.stdout and "TRAJECTORY" not in res.stderr


@pytest.mark.parametrize("fault,frame", [("spike", "robot"), ("step", "robot"), ("jump", "robot"),
                                         ("spike", "object")])
def test_replay_refuses_a_spike_or_step_naming_the_file_row(tmp_path, capsys, fault, frame):
    from keylfd.sim.scenes import make_scene
    from keylfd.sim.world import World

    from keylfd.execution import poses as P

    world = World(make_scene("close_box", 1), seed=0, camera=False)
    traj = expert.expert_trajectory("close_box", world.object_pose(), world.ee_pose())
    assert traj.n_samples > 400
    pos = traj.positions.copy()
    if fault == "spike":
        pos[296, 2] += 0.15  # one sample 15 cm up
    elif fault == "step":
        pos[296:, 2] += 0.20  # everything from row 296 on 20 cm higher
    else:
        pos[296:, 0] += 1.0  # 1 m away
    bad = Trajectory(traj.times, pos, traj.quaternions, traj.keyframe_index, "robot")
    if frame == "object":
        placed = P.robot_to_object(world.object_pose(), bad.poses())
        quats = P.align_quaternion_signs(placed[:, 3:])
        bad = Trajectory(bad.times, placed[:, :3], quats, bad.keyframe_index, "object")
    path = bad.write_csv(tmp_path / f"{fault}.csv")
    code, out, err = _run(["sim", "replay", "--skill", "close_box", "--pose", "1", str(path)], capsys)
    assert code == 2 and out == "", out
    assert err.count("\n") == 1 and f"{fault}.csv" in err and "sample 296 (t = 2.960 s)" in err, err
    assert "refused before moving" in err
