"""Self-improvement on a reduced study: the loop never reads the predicate, the audit reads what a replay
would, records."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from keylfd.execution import poses  # noqa: E402
from keylfd.errors import DataError, InvalidChoiceError  # noqa: E402
from keylfd.monitoring.monitor import GOAL_THRESHOLD  # noqa: E402
from keylfd.sim.scenes.close_box import CloseBoxScene  # noqa: E402
from keylfd.sim.world import World  # noqa: E402
from keylfd.study.beyond import improve  # noqa: E402
from keylfd.study.beyond.improve import SampledPlanner, improve_skill, judge_threshold, refit  # noqa: E402
from keylfd.study.beyond.improve_trials import audit, improvement_batch, improvement_stats  # noqa: E402
from keylfd.study.report.improve import markdown, plot_before_after  # noqa: E402
from keylfd.study.collect.protocol import collect_teacher  # noqa: E402
from keylfd.study.collect.teachers import teacher  # noqa: E402
from keylfd.study.trials.trial import learn_skill, run_trial  # noqa: E402
from keylfd.teach.store import Store  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")

SEED, INDEX, RESTARTS = 0, 1, 2


@pytest.fixture(scope="module")
def demos(tmp_path_factory):
    """Teacher T2's close_box demonstrations, collected here (no study on disk in CI)."""
    path = tmp_path_factory.mktemp("improve") / "T2.sqlite"
    collect_teacher(teacher("T2"), INDEX, path, ("close_box",), seed=SEED, practice=False)
    with Store(path, recover=False) as store:
        return store.to_demoset(teacher="T2").filter(skill="close_box")


@pytest.fixture(scope="module")
def model(demos):
    return learn_skill(demos, RESTARTS, seed=5)


@pytest.fixture
def predicate_calls(monkeypatch):
    """Counts every read of the physics predicate (World.outcome and the scene's own method)."""
    calls = {"world": 0, "scene": 0}

    def counting(cls, name, key):
        original = getattr(cls, name)

        def wrapper(self, *args, **kwargs):
            calls[key] += 1
            return original(self, *args, **kwargs)

        monkeypatch.setattr(cls, name, wrapper)

    counting(World, "outcome", "world")
    counting(CloseBoxScene, "outcome", "scene")
    return calls


def test_improvement_never_reads_the_predicate(model, demos, predicate_calls):
    # The default: the goal judge decides what is kept.
    assert model.judge is not None
    res = improve_skill(model, "close_box", demos, INDEX, SEED, rounds=1, per_round=2, restarts=RESTARTS)
    assert predicate_calls == {"world": 0, "scene": 0}
    assert res.threshold is None and len(res.by_round) == 1
    for p in res.practice:  # the judge's verdict on every practice execution, kept only when it accepts
        assert p.judged is not None and (not p.kept or p.judged)
    assert res.spent == 2 and [p.index for p in res.practice] == [0,
                                                                  1] and [p.pose for p in res.practice] == [1,
                                                                                                            2]
    assert len(res.kept) == sum(p.kept for p in res.practice) <= 2  # keep_best=2 per round
    assert res.skill.goal_model is model.goal_model  # the judge never learns from its own judgements
    assert len(res.n_states) == 2
    # The audit does read it, once per practice execution that ran, as does any judged trial.
    truth = audit(res)
    assert set(truth) == {p.index for p in res.practice if p.outcome.quantities.get("executed")}
    assert predicate_calls["world"] == predicate_calls["scene"] == len(truth)
    run_trial(model, "close_box", 1, seed=7, judge=True)
    assert predicate_calls["world"] == predicate_calls["scene"] == len(truth) + 1


def test_the_kept_world_gives_the_predicate_a_replay_gives(model, demos):
    planner = SampledPlanner(random_state=11)
    first = run_trial(model, "close_box", 2, seed=123, plan=planner, judge=False, keep_world=True)
    assert first.trajectory is not None and first.quantities["executed"] == 1.0
    assert first.success is None and first.final_world is not None
    # The planner's keyframes are the commanded ones, in the perceived object's frame.
    placed = poses.object_to_robot(first.object_pose, planner.keyframes_)
    np.testing.assert_allclose(first.trajectory.keyframe_poses()[:, :3], placed[:, :3], atol=1e-9)
    replays = [run_trial(model, "close_box", 2, seed=123, plan=lambda m, o: first.trajectory, judge=j)
               for j in (False, True, True)]
    for r in replays:
        np.testing.assert_array_equal(r.observations, first.observations)
        assert r.log_likelihood == first.log_likelihood and r.final_world is None
    assert replays[1].success == replays[2].success
    assert replays[1].quantities == replays[2].quantities
    # What the audit reads on the kept World is what the judged replay read at its end.
    kept = first.final_world.outcome()
    assert kept.success == replays[1].success
    assert {k: v for k, v in replays[1].quantities.items() if k in kept.quantities} == kept.quantities


def test_sampled_planner_without_noise_follows_the_default_plan(model):
    planner = SampledPlanner(random_state=3, scale=0.0)
    obj = np.array([0.5, 0.1, 0.0, np.cos(0.3), 0.0, 0.0, np.sin(0.3)])
    traj = planner(model, obj)
    assert planner.states_ == model.state_path().states  # the default planner's path and keyframes
    planned = poses.project_to_se3(improve.planners.plan_keyframes(model.action_model, model.info,
                                                                   planner.states_), "planned")
    np.testing.assert_allclose(planner.keyframes_[:, :3], planned[:, :3], atol=1e-12)
    np.testing.assert_allclose(traj.keyframe_poses()[:, :3], poses.object_to_robot(obj, planned)[:, :3],
                               atol=1e-9)
    paper = SampledPlanner(random_state=3, scale=0.0, planner="alg1")
    paper(model, obj)
    assert paper.states_ in [p.states for p in improve.action.state_paths(model.action_model)]
    with pytest.raises(DataError, match="scale"):
        SampledPlanner(0, scale=-1.0)
    with pytest.raises(InvalidChoiceError, match="planner"):
        SampledPlanner(0, planner="shortest")


def test_refit_adds_kept_executions_with_their_weight(model, demos):
    # any kinesthetic demonstration stands in for a kept execution
    kept = demos.filter(kind="kinesthetic")[:1]
    new = refit(model, demos, list(kept), restarts=RESTARTS, seed=1, weight=3)
    assert new.goal_model is model.goal_model and new.goal_threshold == model.goal_threshold
    assert new.info["n_self_demonstrations"] == 1 and new.info["self_weight"] == 3
    n_frames = sum(len(a) for a in demos.action_sequences()) + 3 * kept[0].n_keyframes
    assert new.action_bic[0].bic == pytest.approx(-2 * new.action_bic[0].log_likelihood
                                                  + new.action_bic[0].n_params * np.log(n_frames))
    with pytest.raises(DataError, match="weight"):
        refit(model, demos, [], restarts=1, seed=1, weight=0)


def test_judge_threshold_rules(demos):
    assert judge_threshold("judge", demos, RESTARTS, 0) is None  # the goal judge decides, no log tau
    assert judge_threshold("paper", demos, RESTARTS, 0) == GOAL_THRESHOLD
    assert judge_threshold(-42, demos, RESTARTS, 0) == -42.0
    cal = judge_threshold("calibrated", demos, RESTARTS, 0)
    assert judge_threshold("strict", demos, RESTARTS, 0) == max(cal, GOAL_THRESHOLD)
    # the calibrated rule is below every held-out score
    assert judge_threshold("median", demos, RESTARTS, 0) >= cal
    with pytest.raises(InvalidChoiceError):
        judge_threshold("oracle", demos, RESTARTS, 0)


def test_improvement_batch_record_and_report(demos, tmp_path):
    batch = improvement_batch("T2", INDEX, "close_box", demos, n_trials=1, seed=SEED, restarts=RESTARTS,
                              rounds=1,
                              per_round=2)
    assert json.loads(json.dumps(batch)) == batch
    assert batch["spent"] == 2 and len(batch["practice"]) == 2 and len(batch["rounds"]) == 1
    assert batch["kept"] == sum(p["kept"] for p in batch["practice"])
    # audited: every practice execution that ran (the kept ones ran)
    assert all(p["success"] is not None for p in batch["practice"] if p["kept"])
    assert batch["precision"] == (None if not batch["kept"] else batch["kept_successful"] / batch["kept"])
    j = batch["judge"]
    accepted = [p for p in batch["practice"] if p["judged"]]
    good = [p for p in batch["practice"] if p["success"]]
    assert j["accepted"] == len(accepted) and j["successes"] == len(good)
    assert j["accepted_successful"] == sum(bool(p["success"]) for p in accepted)
    assert [r["trial"] for r in batch["before"]] == [r["trial"] for r in batch["after"]] == [0]
    assert all(isinstance(r["success"], bool) for r in batch["before"] + batch["after"])
    # The default plan after each round on the Table-3 scenes; the last round's is "after".
    assert len(batch["by_round"]) == 1 and batch["by_round"][-1] == batch["after"]
    assert batch["rounds"][0]["success"] == float(batch["after"][0]["success"])
    assert all("quantities" in r for r in batch["before"] + batch["after"])  # for the failure causes
    stats = improvement_stats([batch])
    t2 = stats["skills"]["close_box"]["teachers"]["T2"]
    assert t2["before"]["trials"] == 1 and t2["spent"] == 2
    assert stats["overall"]["after"] == t2["after"] == stats["teachers"]["T2"]["after"]
    by_round = stats["skills"]["close_box"]["overall"]["by_round"]
    assert [r["round"] for r in by_round] == [0] and by_round[0]["judge"]["accepted"] == j["accepted"]
    text = markdown(stats)
    assert "| close_box | T2 |" in text and "Self-improvement" in text and "judge precision" in text
    won = int(batch["after"][0]["success"])
    assert f"| close_box | 0 | {100 * won}% ({won}/1) |" in text  # the round's success, with its counts
    png = plot_before_after(stats, tmp_path / "improve.png")
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
