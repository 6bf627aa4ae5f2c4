"""The reduced study end to end: results layout, reproducibility, dropped demonstrations in the report,
CLI."""

from __future__ import annotations

import json
import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from keylfd import cli  # noqa: E402
from keylfd.study.report.write import write_report  # noqa: E402
from keylfd.study.results import read_results, results_schema_check  # noqa: E402
from keylfd.study.run import StudyConfig, quick_config, run_study  # noqa: E402
from keylfd.teach.store import Store  # noqa: E402

from _reduced_study import reduced_study_settings  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")


@pytest.fixture(scope="module")
def study(reduced_study):
    """quick_config(seed=3) on 2 worker processes (tests/conftest.py: shared with the Ray equivalence)."""
    return reduced_study


def test_results_have_every_table_field(study):
    out, run = study
    results_schema_check(run.results)
    r = read_results(out / "results.json")
    entry = r["skills"]["close_box"]
    assert r["meta"]["config"]["n_trials"] == 2 and r["meta"]["seed"] == 3
    assert set(entry["execution"]["per_teacher"]) == {"T1", "T2"}
    for t in ("T1", "T2"):
        ex = entry["execution"]["per_teacher"][t]
        assert ex["trials"] == 2 and 0 <= ex["successes"] <= 2
        for rule in ("paper", "calibrated"):
            m = entry["monitoring"][rule]["per_teacher"][t]
            assert m["tp"] + m["tn"] + m["fp"] + m["fn"] == 2
    # Physics is the ground truth: every execution's success agrees with its recorded lid angle / tilt.
    for e in entry["executions"]:
        q = e["quantities"]
        physical = q["lid_angle_deg"] < 5 and q["box_tilt_deg"] < 5 and q["box_shift_m"] < 0.03
        assert e["success"] == physical
    assert [e["pose"] for e in entry["executions"] if e["teacher"] == "T1"] == [1, 2]
    # Every planner on the same scenes; Alg. 1's is Table 3; a failure has a cause, a success none.
    from keylfd.execution.planning import DEFAULT_PLANNER, PLANNERS
    from keylfd.study.trials.monitoring import CAUSES

    assert set(entry["execution_by_planner"]) == {"alg1", DEFAULT_PLANNER} <= set(PLANNERS)
    assert entry["default_planner"] == DEFAULT_PLANNER
    assert entry["execution_by_planner"]["alg1"]["overall"] == entry["execution"]["overall"]
    for name, block in entry["execution_by_planner"].items():
        assert entry["execution_planner"][name] == block["overall"]["rate"]
        assert sum(r["trials"] for r in block["per_teacher"].values()) == 4
        for e in block["executions"]:
            assert (e["failure_cause"] is None) == e["success"]
            assert e["failure_cause"] in CAUSES or e["success"]
        assert sum(entry["failure_causes"][name]["overall"].values()) == 4 - block["overall"]["successes"]
    for e in entry["executions"]:
        assert (e["failure_cause"] is None) == e["success"]
    for name in ("report.md", "report.html", "table3.csv", "executions.csv"):
        assert (out / name).is_file()


def test_dropped_demonstration_is_reported(study):
    out, run = study
    dropped = run.results["skills"]["close_box"]["dropped"]
    leaning = [d for d in dropped if d["teacher"] == "T2" and d["kind"] == "goal_only" and d["index"] == 0]
    assert len(leaning) == 1, dropped
    assert any(w in leaning[0]["reason"] for w in ("occluded", "no object", "not found"))
    with Store(out / "sessions" / "T2.sqlite", recover=False) as store:
        statuses = [d["status"] for d in store.list_demos()]
    assert statuses.count("abandoned") == sum(d["teacher"] == "T2" for d in dropped)
    assert len(run.demoset.filter(teacher="T2")) == 9 - statuses.count("abandoned")


# A whole second reduced study: by default the Ray equivalence (test_study_parallel.py) is the same-seed rerun
# of the shared study, byte for byte; this in-process one is its slower variant.
@pytest.mark.slow
def test_same_seed_same_results(study, tmp_path):
    out, _ = study
    config, profiles = reduced_study_settings()
    assert config == quick_config(seed=3)
    again = run_study(config, tmp_path, jobs=1, progress=False, profiles=profiles)  # in-process
    write_report(again.results, tmp_path)
    assert (tmp_path / "results.json").read_bytes() == (out / "results.json").read_bytes()


def test_cli_rejects_a_study_of_one_teacher(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_:  # an option out of its range is a usage error (argparse)
        cli.main(["study", "--teachers", "1", "--out", str(tmp_path), "--no-progress"])
    assert exit_.value.code == 2
    assert "teachers" in capsys.readouterr().err
    with pytest.raises(Exception):
        StudyConfig(n_trials=0)


def test_cli_has_the_study_command():
    args = cli.build_parser().parse_args(["study", "--quick", "--out", "x", "--jobs", "1"])
    assert args.quick and args.jobs == 1 and args.func.__name__ == "cmd_study"
    assert json.loads(json.dumps(quick_config().as_dict()))["skills"] == ["close_box"]
