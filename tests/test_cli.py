import json
import subprocess
import sys

import numpy as np
import pytest

from keylfd.cli import build_parser, main
from keylfd.data.synthetic import synthetic_demoset, synthetic_observations
from keylfd.execution.planning import PLANNERS
from keylfd.execution.trajectory import Trajectory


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
    assert out["progress"] is None and out["precondition"] is None and out["config"]["restarts"] == 2


def test_learn_can_save_early_stop_and_precondition(tmp_path, capsys):
    demos = synthetic_demoset().save(tmp_path / "demos.npz")
    assert main(["learn", str(demos), "-o", str(tmp_path / "s.npz"), "--restarts", "1", "--seed", "4",
                 "--early-stop", "--precondition"]) == 0
    assert "progress thresholds, pre-condition check" in " ".join(capsys.readouterr().out.split())
    assert main(["info", str(tmp_path / "s.npz"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["config"]["restarts"] == 1 and out["config"]["random_state"] == 4
    assert len(out["progress"]["thresholds"]) >= 1 and np.isfinite(out["precondition"]["threshold"])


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
                         text=True, timeout=600)
    assert out.returncode == 0, out.stderr
    assert "Action model" in out.stdout and "Goal model" in out.stdout and "BIC" in out.stdout
    assert "good execution (lid closes): SUCCESS" in out.stdout
    assert "bad execution (lid falls back open): FAILURE" in out.stdout
    assert "select_bic:" not in out.stderr  # the BIC tables are printed once, on stdout


def _session_store(tmp_path, demos):
    """A session store of teacher t1 holding ``demos`` as close_box demonstrations."""
    store_mod = pytest.importorskip("keylfd.teach.store",
                                    reason="the teaching package provides the session store")
    from keylfd.teach.capture import CapturedKeyframe

    db = tmp_path / "session.sqlite"
    with store_mod.Store(db) as store:
        session = store.begin_session("t1")
        for d in demos:
            demo_id = store.start_demo(session, "t1", "close_box", d.kind)
            kfs = [CapturedKeyframe("go here", kf.action, kf.action, kf.goal,
                                    np.array([0.5, 0, 0.07, 1, 0, 0, 0.0]),
                                    np.array([0.25, 0.25, 0.15]), np.zeros((0, 3), np.float32),
                                    np.zeros((0, 3), np.uint8), 0.0) for kf in d.keyframes]
            store.commit_demo(demo_id, kfs)
    return db


def test_learn_from_a_session_store(tmp_path, capsys):
    demos = synthetic_demoset()
    db = _session_store(tmp_path, demos)
    out = tmp_path / "skill.npz"
    assert main(["learn", str(db), "--teacher", "t1", "--skill", "close_box", "-o", str(out),
                 "--restarts", "2"]) == 0
    assert main(["info", str(out), "--json"]) == 0
    info = json.loads(capsys.readouterr().out.splitlines()[-1])
    assert info["info"]["n_goal_demonstrations"] == len(demos)
    assert main(["learn", str(db), "--teacher", "nobody", "-o", str(tmp_path / "x.npz")]) == 2
    assert "nobody" in capsys.readouterr().err


def test_learn_from_a_store_loads_no_perception_nor_rich(tmp_path):
    # issue 21: keylfd learn <= 1 s; importing perception, the robot interfaces and rich cost it ~0.2 s
    db = _session_store(tmp_path, synthetic_demoset())
    argv = ["learn", str(db), "-o", str(tmp_path / "s.npz"), "--restarts", "1"]
    watched = ("keylfd.perception", "keylfd.robot", "rich")
    code = (f"import sys\nfrom keylfd.cli import main\nassert main({argv!r}) == 0\n"
            f"print('loaded:', *(m for m in {watched!r} if m in sys.modules))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.splitlines()[0].startswith("learned: action model")
    assert out.stdout.splitlines()[-1] == "loaded:"


def test_plan_without_output_prints_the_csv(skill_file, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    capsys.readouterr()
    assert main(["plan", str(skill_file)]) == 0
    out = capsys.readouterr().out
    assert out.startswith("# frame: object\n") and "t,x,y,z,qw,qx,qy,qz" in out
    (tmp_path / "p.csv").write_text(out)
    assert Trajectory.read_csv(tmp_path / "p.csv").n_samples == out.count("\n") - 3
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.csv"]  # nothing else written


def _cli(*argv, **kw):
    return subprocess.run([sys.executable, "-m", "keylfd.cli", *map(str, argv)], capture_output=True,
                          text=True, timeout=600, **kw)


def _one_line_exit_2(res, *words):
    assert res.returncode == 2, res.stderr
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.stderr, res.stderr
    for w in words:
        assert w in res.stderr, res.stderr


@pytest.mark.parametrize("argv", [
    ["learn", "DEMOS", "-o", "x.npz", "--seed", "-1"],
    ["demo", "--seed", "-1"],
    ["sim", "expert", "--skill", "touch", "--seed", "-1"],
    ["study", "--quick", "--seed", "-1"],
    ["teach", "--seed", "-1"],
    ["learn", "DEMOS", "-o", "x.npz", "--restarts", "0"],
    ["plan", "SKILL", "--dt", "1e-9"],
    ["plan", "SKILL", "--v-avg", "nan"],
    ["plan", "SKILL", "--angular-speed", "-1"],
    ["monitor", "SKILL", "obs.csv", "--threshold", "inf"],
    ["sim", "replay", "--skill", "touch", "t.csv", "--settle", "-1"],
    ["sim", "render", "--skill", "pour", "--beans", "100000", "-o", "x.png"],
    ["study", "--teachers", "1"],
    ["study", "--jobs", "0"],
])
def test_out_of_range_options_are_one_line_before_any_work(argv, skill_file, tmp_path):
    argv = [str(skill_file) if a == "SKILL" else str(skill_file.parent / "demos.npz") if a == "DEMOS" else a
            for a in argv]
    res = _cli(*argv, cwd=tmp_path)
    _one_line_exit_2(res, "expected a")
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_learn_refuses_to_replace_its_input(tmp_path):
    demos = synthetic_demoset().save(tmp_path / "demos.npz")
    before = demos.read_bytes()
    assert main(["learn", str(demos), "-o", str(demos), "--restarts", "1"]) == 2
    (tmp_path / "link.npz").symlink_to(demos)
    assert main(["learn", str(demos), "-o", str(tmp_path / "link.npz"), "--restarts", "1"]) == 2
    assert main(["learn", str(tmp_path / "link.npz"), "-o", str(demos), "--restarts", "1"]) == 2
    (tmp_path / "hard.npz").hardlink_to(demos)
    assert main(["learn", str(demos), "-o", str(tmp_path / "hard.npz"), "--restarts", "1"]) == 2
    res = _cli("learn", "demos.npz", "-o", "./demos.npz", cwd=tmp_path)
    _one_line_exit_2(res, "replace the input")
    assert demos.read_bytes() == before


def test_plan_refuses_to_replace_the_skill(skill_file, tmp_path):
    copy = tmp_path / "skill.npz"
    copy.write_bytes(skill_file.read_bytes())
    assert main(["plan", str(copy), "-o", str(copy)]) == 2
    assert copy.read_bytes() == skill_file.read_bytes()


@pytest.mark.parametrize("content", ["foreign", "empty", "text"])
def test_reading_a_file_that_is_not_a_store_leaves_it_byte_for_byte(tmp_path, content):
    import hashlib
    import sqlite3

    path = tmp_path / f"{content}.sqlite"
    if content == "foreign":
        con = sqlite3.connect(path)  # rollback journal: byte 19 (read version) is 1; WAL would make it 2
        con.execute("CREATE TABLE notes (x)")
        con.execute("INSERT INTO notes VALUES ('mine')")
        con.commit()
        con.close()
        assert path.read_bytes()[18:20] == b"\x01\x01"
    elif content == "empty":
        path.write_bytes(b"")
    else:
        path.write_text("just some text " * 100)
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    for argv in (["learn", path, "-o", tmp_path / "s.npz"], ["sessions", "list", path],
                 ["sessions", "export", path, "-o", tmp_path / "d.npz"]):
        res = _cli(*argv)
        _one_line_exit_2(res, "not a keylfd session store")
        assert hashlib.sha256(path.read_bytes()).hexdigest() == digest
    assert sorted(p.name for p in tmp_path.iterdir()) == [path.name]  # no journal, no output


def test_plan_sample_budget_names_the_option(skill_file, tmp_path):
    pose = ["--object-pose", "0.55", "0", "0.07", "1", "0", "0", "0"]
    for extra, option in ((["--angular-speed", "0.001"], "--angular-speed"),
                          (["--v-avg", "0.001", "--dt", "0.001"], "--v-avg")):
        res = _cli("plan", skill_file, *pose, *extra, "-o", tmp_path / "t.csv")
        _one_line_exit_2(res, "over the budget of 200000 samples", f"raise {option} or --dt")
    assert not (tmp_path / "t.csv").exists()


def test_plan_into_a_closed_pipe_is_quiet(skill_file):
    proc = subprocess.Popen([sys.executable, "-m", "keylfd.cli", "plan", str(skill_file), "--dt", "0.001"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    assert proc.stdout.readline().startswith(b"# frame:")
    proc.stdout.close()  # as `| head -1` does
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=600) in (0, 141) and err == ""


def test_broken_pipe_in_main_is_status_141(skill_file, monkeypatch, capsys):
    import os

    from keylfd.cli import core as core_commands

    def closed(args):
        raise BrokenPipeError(32, "Broken pipe")

    saved = os.dup(1)
    try:
        monkeypatch.setattr(core_commands, "cmd_info", closed)
        assert main(["info", str(skill_file)]) == 141
    finally:
        os.dup2(saved, 1)
        os.close(saved)
    assert "Traceback" not in capsys.readouterr().err


def test_a_json_file_named_npz_is_not_an_npz(skill_file, tmp_path):
    fake = tmp_path / "demos.npz"
    fake.write_text(json.dumps({"demonstrations": []}))
    for argv in (["learn", fake, "-o", tmp_path / "s.npz"], ["info", fake], ["monitor", skill_file, fake]):
        res = _cli(*argv)
        _one_line_exit_2(res, "demos.npz: not a .npz file (a text file)")
        assert "pickle" not in res.stderr


def test_observation_width_error_names_the_file(skill_file, tmp_path):
    obs = tmp_path / "narrow_obs.csv"
    np.savetxt(obs, np.zeros((3, 12)), delimiter=",")
    res = _cli("monitor", skill_file, obs)
    _one_line_exit_2(res, "narrow_obs.csv", "(p, 43)", "got (3, 12)")


def test_plan_with_each_planner_and_a_bad_name(skill_file, tmp_path, capsys):
    for name in PLANNERS:
        assert main(["plan", str(skill_file), "--planner", name, "-o", str(tmp_path / f"{name}.csv")]) == 0
        assert Trajectory.read_csv(tmp_path / f"{name}.csv").frame == "object"
    capsys.readouterr()
    assert main(["plan", str(skill_file), "--planner", "fastest"]) == 2
    err = capsys.readouterr().err
    assert "planner" in err and "'viterbi'" in err and "Traceback" not in err
