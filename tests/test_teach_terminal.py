"""The text front end on the simulator: a terminal session (pexpect) and scripted sessions."""

from __future__ import annotations

import os
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("mujoco", reason="the simulator (sim extra) is needed")
pexpect = pytest.importorskip("pexpect", reason="pexpect (test extra) drives the terminal")

from keylfd.execution import poses  # noqa: E402
from keylfd.cli import main  # noqa: E402
from keylfd.teach.store import Store  # noqa: E402

KEYLFD = str(Path(sys.executable).with_name("keylfd"))
Q = "0.1305 0 0.9914 0"  # fingers down, pitched 15 deg towards the box's front


def kinesthetic(dy: float) -> list[str]:
    """A close-the-box demonstration through the arm: behind the lid, under it, push it over, press."""
    path = [(-0.28, 0.375), (-0.26, 0.125), (-0.08, 0.185), (0.06, 0.135), (0.06, 0.095), (0.06, 0.275)]
    lines = ["close your hand", "release your arm"]
    for i, (x, z) in enumerate(path):
        lines.append(f"move {x} {dy} {z} {Q}")
        lines.append("start here" if i == 0 else "end here" if i == len(path) - 1 else "go here")
    return lines + ["hold your arm", "reset"]


GOAL_ONLY = ["watch me do it", "start here", "lid 70", "go here", "lid 30", "go here", "lid 0", "end here"]
SESSION = (["let's begin the experiment", "let's learn a new skill"] + kinesthetic(0.0) + kinesthetic(0.01)
           + GOAL_ONLY + ["learn", "reset", "close your hand", "try it"])


def check_store(db: Path, teacher: str) -> None:
    with Store(db, recover=False) as store:
        demos = store.list_demos()
        assert [(d["teacher"], d["skill"], d["kind"], d["n_keyframes"], d["status"]) for d in demos] == [
            (teacher, "close_box", "kinesthetic", 6, "complete"),
            (teacher, "close_box", "kinesthetic", 6, "complete"),
            (teacher, "close_box", "goal_only", 4, "complete")]
        ds = store.to_demoset(teacher=teacher, skill="close_box")
        raw = store.keyframe_data(demos[0]["id"])
    assert [d.kind for d in ds] == ["kinesthetic", "kinesthetic", "goal_only"]
    assert all(kf.goal.shape == (43,) for d in ds for kf in d.keyframes)
    # Action keyframes: where the script put the arm, in the object frame perception gave (within the
    # guiding error and the perceived-vs-true object pose difference).
    np.testing.assert_allclose(ds[0].actions()[0, :3], [-0.28, 0.0, 0.375], atol=0.03)
    np.testing.assert_allclose(ds[0].actions()[3, :3], [0.06, 0.0, 0.135], atol=0.03)
    assert all(kf.action is None for kf in ds[2].keyframes)
    # The raw object points of every keyframe are kept (perception's segment of the box).
    assert all(len(k["object_xyz"]) > 500 and k["object_rgb"].shape == k["object_xyz"].shape for k in raw)
    # The box pose at the first keyframe is the object frame: the recorded robot-frame ee pose maps onto it.
    np.testing.assert_allclose(poses.robot_to_object(ds[0].object_pose, raw[1]["ee_pose"]),
                               ds[0].actions()[1],
                               atol=1e-9)


def test_terminal_session_two_kinesthetic_one_goal_only(tmp_path):
    db = tmp_path / "s.sqlite"
    env = {**os.environ, "MUJOCO_GL": "egl", "TERM": "dumb", "PYTHONUNBUFFERED": "1"}
    child = pexpect.spawn(KEYLFD, ["teach", "--skill", "close_box", "--db", str(db), "--teacher", "ann",
                                   "--seed", "0", "--no-speak"], env=env, encoding="utf-8", timeout=600,
                          cwd=str(tmp_path))
    try:
        child.expect("keylfd> ")
        child.sendline("end here")  # not valid yet: says why and what is valid
        child.expect("not done: .*experiment has not begun")
        child.expect("valid now: let's begin the experiment")
        child.expect("keylfd> ")
        child.send("let's beg\t")  # readline completes the phrase
        child.sendline("")
        child.expect("ok: the experiment has begun")
        for line in SESSION[1:]:
            child.expect("keylfd> ")
            child.sendline(line)
            child.expect(r"\r\nok: ")
        child.expect(r"simulator: (success|failure)")
        tried = child.before + child.after
        child.expect("keylfd> ")
        child.sendline("quit")
        child.expect(pexpect.EOF)
    finally:
        child.close(force=True)
    assert child.exitstatus == 0
    assert "tried close_box:" in tried
    check_store(db, "ann")


@pytest.mark.slow
def test_scripted_session_and_its_mistakes(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    script = tmp_path / "session.txt"
    mistakes = ["start here", "move 1 2 3", "move a b c d e f g", "lid 200", "wait 99", "reset 7", "dance"]
    script.write_text("\n".join(mistakes + ["# a comment", ""] + SESSION
                                + ["start here", "reset", "go here", "end here", "quit", "end here"]) + "\n")
    db = tmp_path / "s.sqlite"
    assert main(["teach", "--script", str(script), "--db", str(db), "--teacher", "bob", "--no-speak"]) == 1
    captured = capsys.readouterr()
    out = captured.out
    assert out.count("✘ not done:") == len(mistakes) + 1  # + the reset during a demonstration
    assert captured.err.count("\n") == 1
    assert f"{len(mistakes) + 1} lines not carried out: 1 (start here)" in captured.err
    assert "move: expected X Y Z QW QX QY QZ" in out and "lid: angle 200" in out
    assert "reset: a demonstration is in progress" in out
    assert "'dance' is not a command" in out
    assert "simulator: " in out
    assert out.rstrip().endswith("> quit")  # nothing after quit
    with Store(db, recover=False) as store:
        kinds = [(d["kind"], d["n_keyframes"], d["status"]) for d in store.list_demos()]
    assert kinds[3:] == [("kinesthetic", 3, "complete")]
    assert main(["teach", "--script", str(tmp_path / "missing.txt"), "--db", str(db), "--no-speak"]) == 2


def teach_script(tmp_path, lines, *extra, capsys):
    script = tmp_path / "lesson.txt"
    script.write_text("\n".join(lines) + "\n", encoding="utf-8")
    db = tmp_path / "lesson.sqlite"
    status = main(["teach", "--script", str(script), "--db", str(db), "--no-speak", *extra])
    captured = capsys.readouterr()
    return status, captured.out, captured.err, db


MOVE = "move {} 0 {} 0.1305 0 0.9914 0"
BEGUN = ["let's begin the experiment", "let's learn a new skill", "close your hand", "release your arm"]


def test_a_move_that_misses_its_pose_fails_and_marks_no_keyframe(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    lines = BEGUN + ["move 5 5 5 1 0 0 0",  # out of reach: the 7964 mm "ok"
                     "start here",  # refused: it would record where the failed move left the arm
                     MOVE.format(-0.28, 0.375), "start here",
                     MOVE.format(0.0, 0.05),  # into the box: blocked about 45 mm short
                     "go here",  # refused
                     MOVE.format(-0.26, 0.125), "go here", MOVE.format(-0.08, 0.185), "end here"]
    status, out, err, db = teach_script(tmp_path, lines, capsys=capsys)
    assert status == 1
    misses = [line for line in out.splitlines() if line.startswith("✘ not done: move: the arm stopped")]
    assert len(misses) == 2 and all("tolerance 20 mm" in m and "back where it was" in m for m in misses)
    assert 7900 < int(misses[0].split("stopped ")[1].split(" mm")[0]) < 8000
    assert out.count("marks no keyframe: the last move missed its pose") == 2
    assert "ok: demonstration saved with 3 keyframes" in out
    assert err.count("\n") == 1
    assert "4 lines not carried out: 5 (move 5 5 5 1 0 0 0), 6 (start here), 9 (" in err
    with Store(db, recover=False) as store:
        (demo,) = store.to_demoset()
    # The keyframes are where the successful moves put the arm (the failed ones left no trace).
    np.testing.assert_allclose(demo.actions()[:, [0, 2]], [[-0.28, 0.375], [-0.26, 0.125], [-0.08, 0.185]],
                               atol=0.03)


def test_a_script_ending_in_a_demonstration_exits_1_and_says_why(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    status, out, err, db = teach_script(tmp_path,
                                        BEGUN + [MOVE.format(-0.28, 0.375), "start here", "go here"],
                                        capsys=capsys)
    assert status == 1 and "✘" not in out
    assert err.strip().endswith("the demonstration started at line 6 was not ended (say 'end here'); it is "
                                "recorded as abandoned") and err.count("\n") == 1
    with Store(db, recover=False) as store:
        assert [d["status"] for d in store.list_demos()] == ["abandoned"]


def test_learn_with_one_kinesthetic_demonstration_fails_the_script(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    lines = BEGUN + [MOVE.format(-0.28, 0.375), "start here", MOVE.format(-0.26, 0.125), "end here",
                     "hold your arm", "reset"] + GOAL_ONLY + ["learn"]
    status, out, err, _ = teach_script(tmp_path, lines, capsys=capsys)
    assert status == 1
    assert "✘ not done: 'learn' failed: Skill.learn: the action model needs at least 2 kinesthetic" in out
    assert f"1 line not carried out: {len(lines)} (learn)" in err and "at least 2 kinesthetic" in err


def test_refusals_are_printed_once_with_a_suggestion(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    status, out, err, _ = teach_script(tmp_path,
                                       ["let's begin the experiment", "start her", "end here", "mvoe 1"],
                                       capsys=capsys)
    assert status == 1
    assert "✘ not done: 'start her' is not a command; did you mean 'start here'?" in out
    assert "✘ not done: 'mvoe 1' is not a command; did you mean 'move'?" in out
    assert out.count("no demonstration is in progress") == 1
    assert err.count("\n") == 1 and "->" not in err  # the session's log line is not printed as well


def test_a_script_that_is_not_utf8_is_one_error(tmp_path, capsys):
    script = tmp_path / "latin1.txt"
    script.write_bytes("let's begin the experiment\n# café\n".encode("latin-1"))
    db = tmp_path / "s.sqlite"
    assert main(["teach", "--script", str(script), "--db", str(db), "--no-speak"]) == 2
    err = capsys.readouterr().err
    assert err == (f"keylfd teach: error: {script}: not UTF-8 text: byte 0xe9 at byte offset 32 (line 2); "
                   "save the script as UTF-8\n")
    assert not db.exists()


@pytest.mark.slow
def test_the_readmes_first_skill_script_works_as_written(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("MUJOCO_GL", "egl")
    monkeypatch.chdir(tmp_path)  # as in the README: the store is session.sqlite in the working directory
    script = Path(__file__).parents[1] / "examples" / "first_skill.txt"
    assert f"keylfd teach --script examples/{script.name}" in (script.parents[1] / "README.md").read_text()
    assert main(["teach", "--script", str(script), "--no-speak"]) == 0
    captured = capsys.readouterr()
    assert "✘" not in captured.out and captured.err == ""
    assert "ok: learned close_box from 3 demonstrations" in captured.out
    assert "ok: tried close_box: " in captured.out and "simulator: " in captured.out
    with Store(tmp_path / "session.sqlite", recover=False) as store:
        assert [(d["kind"], d["status"]) for d in store.list_demos()] == [
            ("kinesthetic", "complete"), ("kinesthetic", "complete"), ("goal_only", "complete")]
