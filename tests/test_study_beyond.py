"""``keylfd study --improve``: the four beyond-the-paper sections on a reduced study, end to end."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from keylfd.errors import DataError, InvalidChoiceError  # noqa: E402
from keylfd.study.beyond.experiments import BeyondConfig  # noqa: E402
from keylfd.study.report.beyond import md_to_html  # noqa: E402
from keylfd.study.beyond.experiments import split_timings  # noqa: E402
from keylfd.study.report.write import write_report  # noqa: E402
from keylfd.study.results import read_results  # noqa: E402
from keylfd.study.run import StudyConfig, run_study  # noqa: E402
from keylfd.study.trials import benchmark  # noqa: E402
from keylfd.study.trials.benchmark import VARIANTS, benchmark_items  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")


def one_run_of_each_variant(skills, seed):
    """The benchmark's first execution of every variant at pose 1 (5 of close_box's 48)."""
    first: dict = {}
    for item in benchmark_items(skills, seed):
        if item[1] == 1:
            first.setdefault((item[0], item[3]), item)
    return list(first.values())


@pytest.fixture(scope="module")
def improved(tmp_path_factory):
    out = tmp_path_factory.mktemp("beyond")
    config = StudyConfig(n_teachers=2, n_trials=2, seed=1, restarts=2, skills=("close_box",), practice=False)
    # The study's benchmark reads its items from benchmark_items in the parent process; one execution per
    # variant exercises every step from execution to report (test_study_benchmark.py checks the 48 items
    # and the scoring), at a tenth of the physics.
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(benchmark, "benchmark_items", one_run_of_each_variant)
        run = run_study(config, out, jobs=2, progress=False,
                        beyond=BeyondConfig(rounds=1, per_round=2, tries=2))
    files = write_report(run.results, out)
    return out, run, files


def test_every_section_is_in_results_and_report(improved):
    out, run, files = improved
    beyond = read_results(out / "results.json")["beyond"]
    assert set(beyond) >= {"settings", "early_stop", "retry", "improvement", "precondition"}
    assert beyond["settings"]["rounds"] == 1 and beyond["settings"]["tries"] == 2
    early = beyond["early_stop"]["close_box"]
    assert set(early["per_teacher"]) == {"T1", "T2"}
    # Every Table-3 execution is replayed through its teacher's judge progress thresholds (from results).
    assert len(early["executions"]) == 4 and early["score"] == "judge" and early["unwatched"] == []
    results = read_results(out / "results.json")
    judges = results["skills"]["close_box"]["judge"]["per_teacher"]
    for t, thresholds in early["progress"].items():
        assert thresholds == judges[t]["progress"]["thresholds"]
    table3 = {(e["teacher"], e["trial"]): e for e in results["skills"]["close_box"]["executions"]}
    for e in early["executions"]:
        assert e["running"] == table3[(e["teacher"], e["trial"])]["judge"]["running"]
    retry = beyond["retry"]["close_box"]
    assert set(retry["per_teacher"]) == {"T1", "T2"}
    for episode in (e for b in beyond["retry_episodes"] for e in b["episodes"]):
        assert 1 <= len(episode["tries"]) <= 2
        # The robot stops at the first try its judge accepts, and only there.
        assert [t["judged_success"] for t in episode["tries"][:-1]] == [False] * (len(episode["tries"]) - 1)
        # Each try that planned is another plan: another state path or other keyframes.
        planned = [(tuple(t["states"]), str(t["keyframes"])) for t in episode["tries"] if t["kind"]]
        assert len(set(planned)) == len(planned)
    summary = results["summary"]["close_box"]
    assert len(summary["retry_by_tries"]) == 2 and summary["retry_by_tries"][-1] == summary["retry"]
    assert summary["retry_precision"] == retry["overall"]["judge"]["precision"]
    assert set(summary) >= {"execution", "execution_planner", "retry", "improvement", "early_stop"}
    causes = results["skills"]["close_box"]["failure_causes_beyond"]
    assert set(causes) == {"one_try", "retry", "practice"}
    # Every failure has one cause: each column adds up to that stage's failures.
    episodes = [e for b in beyond["retry_episodes"] for e in b["episodes"]]
    practised = [r for b in beyond["improvement_batches"] for r in b["after"]]
    entry = results["skills"]["close_box"]
    one_try = entry["execution_by_planner"][entry["default_planner"]]["executions"]
    for stage, rows in (("one_try", one_try), ("retry", episodes), ("practice", practised)):
        assert sum(causes[stage]["overall"].values()) == sum(not r["success"] for r in rows), stage
    for batch in beyond["improvement_batches"]:
        assert batch["spent"] == 2 and len(batch["after"]) == 2
        assert batch["settings"]["threshold_rule"] == "judge" and len(batch["by_round"]) == 1
    pre = beyond["precondition"]["skills"]["close_box"]
    assert pre["rules"]
    md = (out / "report.md").read_text()
    for title in ("# Beyond the paper", "early stop", "Self-improvement", "Pre-condition check"):
        assert title.lower() in md.lower()
    page = (out / "report.html").read_text()
    assert "<h1>Beyond the paper</h1>" in page and page.rstrip().endswith("</body></html>")
    for name in ("early_stop.png", "retry.png", "improvement.png", "benchmark.png"):
        assert files[name].is_file() and files[name].stat().st_size > 1000
    # The one end-to-end study of the suite with the monitoring benchmark on (StudyConfig's default): its
    # figures reach results.json and the report (the Ray check of its tasks: test_study_parallel.py).
    bench = read_results(out / "results.json")["skills"]["close_box"]["monitoring_benchmark"]
    assert bench["n_executions"] == bench["n_success"] + bench["n_failure"] == len(VARIANTS["close_box"])
    per_variant = {v: c["executions"] for v, c in bench["per_variant"].items()}
    assert per_variant == dict.fromkeys(VARIANTS["close_box"], 1)
    assert set(bench["per_teacher"]) == {"T1", "T2"} and len(bench["executions"]) == bench["n_executions"]
    assert "Monitoring benchmark" in md and (out / "benchmark_observations.npz").is_file()


def test_no_wall_clock_figure_reaches_results_json(improved):
    out, run, _ = improved
    text = (out / "results.json").read_text()
    assert "seconds" not in text
    assert run.beyond_timings and all("seconds" in k for k in run.beyond_timings)


def test_split_timings_and_markdown_subset():
    value, timings = split_timings({"a": 1, "b_seconds": 2.0, "c": [{"seconds": 3, "d": 4}]})
    assert value == {"a": 1, "c": [{"d": 4}]}
    assert timings == {"b_seconds": 2.0, "c.0.seconds": 3}
    page = md_to_html("## Title\n\nSome **bold** and `code`.\n\n| a | b |\n|---|---|\n| 1 | 2 |\n\n- x\n- "
                      "y\n\n![cap](f.png)\n")
    assert "<h2>Title</h2>" in page and "<b>bold</b>" in page and "<code>code</code>" in page
    assert "<tr><th>a</th><th>b</th></tr><tr><td>1</td><td>2</td></tr>" in page
    assert "<ul><li>x</li><li>y</li></ul>" in page and '<img src="f.png" alt="cap">' in page
    assert "---" not in page


def test_bad_settings_are_one_clear_error():
    with pytest.raises(DataError, match="rounds"):
        BeyondConfig(rounds=0)
    with pytest.raises(InvalidChoiceError, match="judge"):
        BeyondConfig(retry_rule="never")
    with pytest.raises(InvalidChoiceError, match="judge"):
        BeyondConfig(judge="oracle")


def test_scene_overlay_draws_each_teachers_states_inside_the_image(improved):
    from keylfd.study.trials.overlays import scene_overlays

    _, run, _ = improved
    overlays = scene_overlays(run.demoset, ["T1", "T2"], ("close_box",), seed=1, restarts=2)
    assert len(overlays) == 1
    o = overlays[0]
    h, w = o.image.shape[:2]
    assert set(o.states) == {"T1", "T2"}
    for points in o.states.values():
        uv = o.pixels(points)
        assert points.shape[1] == 3 and len(points) >= 2
        assert ((uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)).all()
