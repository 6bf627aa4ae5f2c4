"""The study's results dict, its schema check and the written report (keylfd.study.results / report)."""

from __future__ import annotations

import copy
import csv
import json
import math

import numpy as np
import pytest
from PIL import Image
from rich.console import Console

from keylfd.data.demonstration import Demonstration, DemoSet
from keylfd.errors import DataError, FormatError
from keylfd.study.crossval.analysis import cross_validate, teacher_calibrations
from keylfd.study.trials.monitoring import Execution
from keylfd.study.report.write import reading, write_report
from keylfd.study.report.plots import plot_scene
from keylfd.study.results import SceneOverlay
from keylfd.study.report.tables import print_tables
from keylfd.study.results import Dropped, assemble_results, read_results, results_schema_check
from keylfd.data.synthetic import synthetic_demoset

SKILLS = ("close_box", "pour")
TEACHERS = ("p1", "p2")


def demoset() -> DemoSet:
    demos = []
    for k, t in enumerate(TEACHERS):
        for s, skill in enumerate(SKILLS):
            for d in synthetic_demoset(n_kinesthetic=4, n_goal_only=2, seed=10 * k + s):
                demos.append(Demonstration.from_arrays(d.goals(),
                                                       d.actions() if d.kind == "kinesthetic" else None,
                                                       kind=d.kind, teacher=t, skill=skill))
    return DemoSet(demos)


def executions() -> list[Execution]:
    """close_box: p1 fails every time (low success), p2 succeeds; monitoring separates them.
    pour: everything succeeds, but p2's executions score -900 (below the paper's -500)."""
    out = []
    for trial in range(5):
        out.append(Execution("p1", "close_box", trial, trial % 3, False, -5000.0 - trial, (-10.0, -5000.0)))
        out.append(Execution("p2", "close_box", trial, trial % 3, True, -100.0 - trial, (-10.0, -100.0),
                             {"lid_angle": 0.01 * trial}))
        out.append(Execution("p1", "pour", trial, trial % 3, True, -120.0 - trial))
        out.append(Execution("p2", "pour", trial, trial % 3, True, -900.0 - trial))
    return out


def build(seed: int) -> dict:
    ds = demoset()
    cv = cross_validate(ds, restarts=1, seed=seed, n_jobs=2)
    cal = teacher_calibrations(ds, restarts=1, seed=seed, n_jobs=2)
    dropped = [Dropped("p2", "pour", "object fully occluded at keyframe 3", "kinesthetic", 4)]
    return assemble_results(cv, executions(), calibrations=cal, dropped=dropped, seed=seed,
                            config={"restarts": 1, "n_trials": 5})


@pytest.fixture(scope="module")
def results() -> dict:
    return build(seed=5)


@pytest.fixture(scope="module")
def report_dir(results, tmp_path_factory):
    image = np.zeros((90, 120, 3), np.uint8)
    image[:, 60:] = 180
    scene = SceneOverlay(image, {"p1 close_box": np.array([[0.0, 0.0, 1.0], [0.05, 0.02, 1.0]])},
                         intrinsics=np.array([[100.0, 0, 60], [0, 100.0, 45], [0, 0, 1]]),
                         camera_pose=np.array([0, 0, 0, 1.0, 0, 0, 0]))
    out = tmp_path_factory.mktemp("report")
    write_report(results, out, scenes=scene)
    return out


def test_results_layout_and_schema(results):
    results_schema_check(results)
    assert results["meta"]["seed"] == 5 and results["meta"]["versions"]["keylfd"]
    assert results["meta"]["paper_participants"] == {"p1": 1, "p2": 2}
    s = results["skills"]["close_box"]
    assert s["execution"]["per_teacher"]["p1"] == {"successes": 0, "trials": 5, "rate": 0.0}
    assert s["execution"]["overall"]["rate"] == 0.5
    for rule in ("paper", "calibrated"):
        row = s["monitoring"][rule]["per_teacher"]["p1"]
        assert (row["tp"], row["tn"], row["fp"], row["fn"], row["accuracy"]) == (0, 5, 0, 0, 1.0)
    # tau_c of Table 3 is the goal judge; the teacher's whole-sequence calibration stays beside it
    assert s["monitoring"]["calibrated"]["per_teacher"]["p1"]["threshold"] == "judge"
    assert math.isfinite(results["skills"]["close_box"]["calibrations"]["p1"]["threshold"])
    assert results["skills"]["pour"]["dropped"] == [{"teacher": "p2", "skill": "pour", "kind": "kinesthetic",
                                                     "index": 4,
                                                     "reason": "object fully occluded at keyframe 3"}]
    assert results["skills"]["close_box"]["dropped"] == []
    assert set(s["table2a"]) == {"all", "reduced"} and set(s["aggregate"]) == {"all", "reduced", "action"}
    json.dumps(results, allow_nan=False)


@pytest.mark.parametrize("path", [
    ("meta", "seed"),
    ("skills", "pour", "table2a"),
    ("skills", "pour", "table2b", "reduced", "average", "calibrated"),
    ("skills", "close_box", "aggregate", "action"),
    ("skills", "close_box", "monitoring", "calibrated", "per_teacher", "p1", "tp"),
    ("skills", "pour", "execution", "per_teacher", "p2", "rate"),
    ("skills", "close_box", "dropped"),
    ("skills", "close_box", "table2a", "all", "per_teacher", "p2", "paper"),
])
def test_schema_check_names_the_missing_key(results, path):
    broken = copy.deepcopy(results)
    node = broken
    for key in path[:-1]:
        node = node[key]
    del node[path[-1]]
    with pytest.raises(FormatError, match=r"missing key " + r"\.".join(path) + "$"):
        results_schema_check(broken)


def test_assemble_rejects_incomplete_inputs(results):
    ds = demoset()
    cv = cross_validate(ds.filter(skill="pour"), ("table2b",), restarts=1, seed=0, n_jobs=2)
    with pytest.raises(DataError, match="lacks the analyses"):
        assemble_results(cv)
    with pytest.raises(DataError, match="reason"):
        assemble_results({}, dropped=[{"teacher": "p1", "skill": "pour"}])
    with pytest.raises(DataError, match="'calibrated' missing"):
        assemble_results({}, thresholds={"paper": -500.0})


def test_same_seed_reproduces_results_json(results, report_dir, tmp_path):
    write_report(build(seed=5), tmp_path)
    assert (tmp_path / "results.json").read_bytes() == (report_dir / "results.json").read_bytes()
    assert read_results(report_dir / "results.json") == json.loads(json.dumps(results))
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(FormatError, match="not a JSON file"):
        read_results(tmp_path / "bad.json")
    (tmp_path / "old.json").write_text(json.dumps({"format": "keylfd.study.results", "version": 1}))
    with pytest.raises(FormatError, match="old.json: results: missing key meta"):
        read_results(tmp_path / "old.json")


def test_report_files_and_figures(report_dir, results):
    for name in ("results.json", "aggregate.csv", "table2a.csv", "table2b.csv", "table3.csv",
                 "executions.csv",
                 "report.md", "report.html"):
        assert (report_dir / name).stat().st_size > 0, name
    for name in ("execution.png", "monitoring.png", "loglik.png", "running.png", "cross_validation.png",
                 "scene_0.png"):
        with Image.open(report_dir / name) as im:
            assert im.format == "PNG" and im.size[0] > 100 and im.size[1] > 100
            pixels = np.asarray(im.convert("L"), dtype=float)
        assert pixels.std() > 1.0, f"{name} is blank"
    md = (report_dir / "report.md").read_text()
    html = (report_dir / "report.html").read_text()
    for name in ("execution.png", "monitoring.png", "loglik.png", "scene_0.png"):
        assert f"]({name})" in md and f'src="{name}"' in html
    assert html.count("<table>") == md.count("**Table") + md.count("**Aggregate") == 8


def test_csv_tables_carry_the_numbers(report_dir, results):
    with open(report_dir / "table3.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(SKILLS) * len(TEACHERS) * 2
    for r in rows:
        m = results["skills"][r["skill"]]["monitoring"][r["rule"]]["per_teacher"][r["teacher"]]
        assert [int(r[k]) for k in ("tp", "tn", "fp", "fn")] == [m[k] for k in ("tp", "tn", "fp", "fn")]
        assert float(r["accuracy"]) == pytest.approx(m["accuracy"])
    with open(report_dir / "table2a.csv") as fh:
        rows = list(csv.DictReader(fh))
    avg = [r for r in rows if r["skill"] == "pour" and r["variant"] == "reduced" and r["teacher"] == "avg"]
    assert float(avg[0]["accuracy_paper"]) == pytest.approx(
        results["skills"]["pour"]["table2a"]["reduced"]["average"]["paper"])


def test_reading_follows_the_numbers(results):
    text = " ".join(reading(results))
    assert "low execution success (< 50%) for p1 (0/5)" in text
    # close_box: monitoring separates perfectly (100%) against a 50% balance baseline
    assert ("close_box, paper threshold: monitoring accuracy 100.0% (0 false positives, 0 false negatives) "
            "exceeds") in text
    # pour: every execution succeeded, so the baseline is 100%; p2's five at -900 are false negatives at -500
    assert ("pour, paper threshold: monitoring accuracy 50.0% (0 false positives, 5 false negatives) "
            "does not exceed the class-balance baseline of 100.0%") in text
    assert "1 demonstration(s) dropped: p2 (object fully occluded at keyframe 3)" in text


def test_terminal_tables_beside_the_paper(results):
    console = Console(record=True, width=200)
    print_tables(results, console)
    text = console.export_text()
    assert "Table 2(a) 1-vs-rest: close_box" in text and "Table 3 execution" in text
    assert "74.2" in text and "65.8" in text  # the paper's Table 2(a) close-the-box averages
    assert "93.6" in text and "76.7" in text  # Table 2(b)
    assert "0 : 5" in text  # our p1 close_box TN and the paper's participant 2 row alike


def test_scene_projection_and_plot(tmp_path):
    k = np.array([[200.0, 0, 100], [0, 200.0, 80], [0, 0, 1]])
    # camera 2 m above the origin looking straight down: OpenCV z = -world z, y = -world y
    down = np.array([0, 0, 2.0, 0.0, 1.0, 0, 0])  # 180 deg about x
    overlay = SceneOverlay(np.zeros((160, 200, 3), np.uint8), {"s": np.array([[0.1, 0.0, 0.0], [0.0, 0.2,
                                                                                                0.0]])},
                           intrinsics=k, camera_pose=down)
    uv = overlay.pixels(np.array([[0.1, 0.0, 0.0], [0.0, 0.2, 0.0], [0.0, 0.0, 3.0]]))
    np.testing.assert_allclose(uv[0], [100 + 200 * 0.1 / 2, 80])
    np.testing.assert_allclose(uv[1], [100, 80 - 200 * 0.2 / 2])
    assert np.isnan(uv[2]).all()  # behind the camera
    custom = SceneOverlay(overlay.image, overlay.states, project=lambda p: p[:, :2] * 100)
    np.testing.assert_allclose(custom.pixels(np.array([[0.1, 0.2, 0.0]])), [[10.0, 20.0]])
    assert plot_scene(overlay, tmp_path / "scene.png").stat().st_size > 0
    with pytest.raises(DataError, match="intrinsics"):
        SceneOverlay(overlay.image, overlay.states).pixels(np.zeros((1, 3)))
