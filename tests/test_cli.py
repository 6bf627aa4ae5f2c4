import json
import subprocess
import sys

import numpy as np
import pytest

from keylfd.cli import build_parser, main
from keylfd.synthetic import synthetic_demoset, synthetic_observations
from keylfd.trajectory import Trajectory


@pytest.fixture(scope="module")
def skill_file(tmp_path_factory):
    d = tmp_path_factory.mktemp("cli")
    demos = synthetic_demoset().save(d / "demos.npz")
    assert main(["learn", str(demos), "-o", str(d / "skill.npz"), "--restarts", "2"]) == 0
    return d / "skill.npz"


def test_info_json(skill_file, capsys):
    assert main(["info", str(skill_file), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["action_model"]["n_features"] == 7 and out["goal_model"]["n_features"] == 43
    assert out["goal_model"]["bic"][0]["n_states"] >= 1
    assert len(out["action_model"]["startprob"]) == out["action_model"]["n_states"]


def test_plan_writes_csv_in_both_frames(skill_file, tmp_path):
    assert main(["plan", str(skill_file), "--object-pose", "0.55", "0", "0.07", "1", "0", "0", "0",
                 "-o", str(tmp_path / "t.csv")]) == 0
    assert (tmp_path / "t.csv").read_text().startswith("# frame: robot\n")
    assert Trajectory.read_csv(tmp_path / "t.csv").frame == "robot"
    assert main(["plan", str(skill_file), "-o", str(tmp_path / "o.csv")]) == 0
    assert (tmp_path / "o.csv").read_text().startswith("# frame: object\n")


def test_monitor_verdicts(skill_file, tmp_path, capsys):
    good, bad = tmp_path / "good.csv", tmp_path / "bad.npy"
    np.savetxt(good, synthetic_observations(True), delimiter=",")
    np.save(bad, synthetic_observations(False))
    capsys.readouterr()
    assert main(["monitor", str(skill_file), str(good), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["success"] is True
    assert main(["monitor", str(skill_file), str(bad), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["success"] is False


def test_user_errors_are_one_line_without_traceback(skill_file, tmp_path, capsys):
    (tmp_path / "junk.npz").write_bytes(b"not a zip")
    assert main(["info", str(tmp_path / "junk.npz")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "junk.npz" in err and "Traceback" not in err
    np.savetxt(tmp_path / "obs.csv", np.zeros((2, 5)), delimiter=",")
    assert main(["monitor", str(skill_file), str(tmp_path / "obs.csv")]) == 2
    assert "(p, 43)" in capsys.readouterr().err
    assert main(["learn", str(tmp_path / "none.npz"), "-o", str(tmp_path / "s.npz")]) == 2
    assert not (tmp_path / "s.npz").exists()


def test_help_everywhere():
    parser = build_parser()
    commands = parser._subparsers._group_actions[0].choices
    for name in commands:
        with pytest.raises(SystemExit) as exc:
            main([name, "--help"])
        assert exc.value.code == 0
    with pytest.raises(SystemExit) as exc:
        main(["plan"])  # missing argument
    assert exc.value.code == 2


def test_demo_command_runs_in_a_subprocess():
    out = subprocess.run([sys.executable, "-m", "keylfd.cli", "demo", "--restarts", "2"], capture_output=True,
                         text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert "Action model" in out.stdout and "Goal model" in out.stdout and "BIC" in out.stdout
    assert "good execution (lid closes): SUCCESS" in out.stdout
    assert "bad execution (lid falls back open): FAILURE" in out.stdout


def test_learn_from_a_session_store(tmp_path, capsys):
    store_mod = pytest.importorskip("keylfd.teach.store", reason="the teaching package provides the session store")
    from keylfd.teach.capture import CapturedKeyframe

    demos = synthetic_demoset()
    db = tmp_path / "session.sqlite"
    with store_mod.Store(db) as store:
        session = store.begin_session("t1")
        for d in demos:
            demo_id = store.start_demo(session, "t1", "close_box", d.kind)
            kfs = [CapturedKeyframe("go here", kf.action, kf.action, kf.goal, np.array([0.5, 0, 0.07, 1, 0, 0, 0.0]),
                                    np.array([0.25, 0.25, 0.15]), np.zeros((0, 3), np.float32),
                                    np.zeros((0, 3), np.uint8), 0.0) for kf in d.keyframes]
            store.commit_demo(demo_id, kfs)
    out = tmp_path / "skill.npz"
    assert main(["learn", str(db), "--teacher", "t1", "--skill", "close_box", "-o", str(out), "--restarts", "2"]) == 0
    assert main(["info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert info["info"]["n_goal_demonstrations"] == len(demos)
    assert main(["learn", str(db), "--teacher", "nobody", "-o", str(tmp_path / "x.npz")]) == 2
    assert "nobody" in capsys.readouterr().err


def test_plan_without_output_prints_the_csv(skill_file, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    assert main(["plan", str(skill_file)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("# frame: object\n") and "t,x,y,z,qw,qx,qy,qz" in out
    (tmp_path / "p.csv").write_text(out)
    assert Trajectory.read_csv(tmp_path / "p.csv").n_samples == out.count("\n") - 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.csv"]  # nothing else written


def test_plan_with_each_planner_and_a_bad_name(skill_file, tmp_path, capsys):
    for name in ("alg1", "viterbi", "coverage"):
        assert main(["plan", str(skill_file), "--planner", name, "-o", str(tmp_path / f"{name}.csv")]) == 0
        assert Trajectory.read_csv(tmp_path / f"{name}.csv").frame == "object"
    capsys.readouterr()
    assert main(["plan", str(skill_file), "--planner", "fastest"]) == 2
    err = capsys.readouterr().err
    assert "planner" in err and "'viterbi'" in err and "Traceback" not in err
