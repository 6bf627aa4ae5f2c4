"""Online monitoring with early stop and retry (keylfd.study.beyond.online): in the simulator and on hand-made
executions.

The simulated tests learn a goal model and a progress threshold from demonstrations given by the scripted
expert (``keylfd.sim.expert``, which closes the box), perceived exactly as the robot trials perceive.
"""

from __future__ import annotations

import json
import math
import os
import warnings

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from keylfd.execution import poses  # noqa: E402
from keylfd.data.demonstration import DemoSet, Demonstration  # noqa: E402
from keylfd.monitoring.progress import fit_progress_threshold  # noqa: E402
from keylfd.errors import DataError  # noqa: E402
from keylfd.monitoring.monitor import EarlyMonitor, ProgressThreshold  # noqa: E402
from keylfd.sim.expert import SETTLE_SECONDS, expert_keyframes, facing, prepare_hand, settle  # noqa: E402
from keylfd.sim.scenes import make_scene  # noqa: E402
from keylfd.sim.world import World  # noqa: E402
from keylfd.skill import Skill  # noqa: E402
from keylfd.study.trials.monitoring import Execution  # noqa: E402
from keylfd.study.beyond.online import early_decision, early_stop_stats, executions_from_results  # noqa: E402
from keylfd.study.beyond.retry import retry_batch, retry_stats  # noqa: E402
from keylfd.study.report.online import markdown, plot_early, plot_retry  # noqa: E402
from keylfd.study.trials.trial import ANGULAR_SPEED, V_AVG, run_trial  # noqa: E402
from keylfd.study.seeds import derived_seed  # noqa: E402
from keylfd.study.collect.tracking import TrackingPerceiver  # noqa: E402
from keylfd.execution.trajectory import spline  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")
SKILL = "close_box"


def _home() -> np.ndarray:
    world = World(make_scene(SKILL, 1, seed=0), seed=0, camera=False)
    try:
        return world.ee_pose()
    finally:
        world.close()


def expert_planner(home: np.ndarray, **options):
    """``plan(model, object_pose)``: the scripted expert's keyframes (options as ``close_box_keyframes``)."""
    def plan(model, object_pose):
        kf = facing(SKILL, expert_keyframes(SKILL, **options), object_pose, home)
        return spline(poses.object_to_robot(object_pose, kf), v_avg=V_AVG, dt=0.01,
                      angular_speed=ANGULAR_SPEED,
                      frame="robot")
    return plan


def expert_demo(home: np.ndarray, pose: int, seed: int) -> Demonstration:
    """One kinesthetic demonstration by the expert, goal vectors perceived as in the robot trials."""
    world = World(make_scene(SKILL, pose, seed=derived_seed(seed, 1)), seed=derived_seed(seed, 2))
    try:
        prepare_hand(world)
        perceiver = TrackingPerceiver()
        perceiver.expect_placement(SKILL, pose)
        obj = perceiver(world.capture().cloud).box_pose
        traj = expert_planner(home)(None, obj)
        goals = []
        world.follow(traj, on_keyframe=lambda k, w: goals.append(
            perceiver(w.capture().cloud, near=None if k == 0 else obj[:3]).features))
        settle(world, SETTLE_SECONDS[SKILL])
        assert world.outcome().success, "the scripted expert must close the box"
        return Demonstration.from_arrays(np.array(goals), poses.robot_to_object(obj, traj.keyframe_poses()),
                                         teacher="expert", skill=SKILL)
    finally:
        world.close()


@pytest.fixture(scope="module")
def learned():
    warnings.simplefilter("ignore", RuntimeWarning)
    home = _home()
    demos = DemoSet([expert_demo(home, pose, 1000 + i) for i, pose in enumerate((1, 2, 3, 1, 2, 3))])
    # The mechanics of early stop at the HMM's old fixed goal ridge.  With the ridge chosen from these six
    # expert demonstrations (Skill.learn's default) the expert at pose 2 raises a false alarm at keyframe 4
    # (measured; a property of the new goal models that the study's early-stop figures report), which is
    # not what these tests are about.
    model = Skill.learn(demos, restarts=2, random_state=0, goal_ridge=1e-3)
    progress = fit_progress_threshold(demos.goal_sequences(include_goal_only=True), restarts=2,
                                      random_state=0,
                                      reg_covar=1e-3)
    return home, demos, model, progress


def _watched(model, progress, plan, pose, seed):
    monitor = EarlyMonitor(model.goal_model, progress)
    alarms = []

    def watch(k, features):
        if features is None:
            return False
        alarms.append(monitor.check(features))
        return alarms[-1].failed

    return run_trial(model, SKILL, pose, seed, plan=plan, watch=watch), alarms


def test_early_stop_triggers_on_an_early_failure_and_not_on_the_expert(learned):
    home, _, model, progress = learned
    ok, ok_alarms = _watched(model, progress, expert_planner(home), 2, 2002)
    assert ok.success and ok.stopped_at is None and ok.quantities["executed"] == 1.0
    assert len(ok_alarms) == 6 and not any(a.failed for a in ok_alarms)
    # The paper's failure (no clearance under the lid): the hand catches the box and the lid early.
    bad, bad_alarms = _watched(model, progress, expert_planner(home, clearance=False), 2, 2002)
    n_planned = len(expert_keyframes(SKILL, clearance=False))
    assert bad.stopped_at is not None and bad.stopped_at < n_planned - 1
    assert bad_alarms[-1].failed and not any(a.failed for a in bad_alarms[:-1])
    assert bad.quantities["n_keyframes"] == bad.stopped_at + 1  # the arm did not go on
    assert bad.success is False
    # Replaying the run's recorded running scores offline gives the same alarm (decisions use the past only).
    d = early_decision(bad.running, progress, bad.log_likelihood >= -500.0)
    assert d.alarm_at == len(bad_alarms) - 1 and not d.success
    d_ok = early_decision(ok.running, progress, True)
    assert d_ok.alarm_at is None and d_ok.success


def test_retry_uses_a_different_plan_each_time(learned):
    _, demos, _, progress = learned
    # A final threshold no execution can pass: the robot's own monitoring asks for every try.
    b = retry_batch("expert", 0, SKILL, demos, n_trials=1, seed=5, restarts=2, tries=3,
                    final_threshold=math.inf,
                    progress=progress)
    json.dumps(b)
    (ep,) = b["episodes"]
    assert ep["n_tries"] == 3 and [t["try"] for t in ep["tries"]] == [1, 2, 3]
    assert ep["tries"][0]["kind"] == "most_likely"
    assert ep["tries"][0]["seed"] == derived_seed(5, 0, 1, 100)
    assert len({t["seed"] for t in ep["tries"]}) == 3  # the scene is reset (new jitter) between tries
    keyframes = [np.array(t["keyframes"]) for t in ep["tries"]]
    for i in range(3):
        for j in range(i + 1, 3):
            assert keyframes[i].shape != keyframes[j].shape or not np.allclose(keyframes[i], keyframes[j],
                                                                               atol=1e-4)
    assert ep["success"] == ep["tries"][-1]["success"]
    assert ep["any_success"] == any(t["success"] for t in ep["tries"])
    # Accepting every end verdict and never alarming: one try, whatever the physics says.
    low = ProgressThreshold((-1e300,))
    one = retry_batch("expert", 0, SKILL, demos, n_trials=1, seed=5, restarts=2, tries=3,
                      final_threshold=-math.inf, progress=low)
    assert one["episodes"][0]["n_tries"] == 1 and one["episodes"][0]["tries"][0]["judged_success"]
    # The same scene and plan as try 1 above: the same execution up to the early stop.
    assert one["episodes"][0]["tries"][0]["keyframes"] == ep["tries"][0]["keyframes"]


def _ex(teacher, trial, success, running, ll, skill="pour"):
    return Execution(teacher, skill, trial, 1, success, ll, running)


def test_early_stop_stats_known_answers(tmp_path):
    progress = {("A", "pour"): ProgressThreshold((-10.0, -20.0, -30.0)),
                ("B", "pour"): ProgressThreshold((-5.0,))}
    execs = [
        _ex("A", 0, False, [-1.0, -25.0, -26.0, -40.0], -45.0),  # alarm at 1: 2 keyframes before the end
        _ex("A", 1, False, [-1.0, -2.0, -3.0], -600.0),  # no alarm; only the end verdict catches it
        _ex("A", 2, True, [-1.0, -2.0, -3.0], -4.0),  # fine
        _ex("A", 3, True, [-11.0, -12.0], -13.0),  # false alarm at 0
        _ex("B", 0, False, [-1.0, -6.0], -7.0),  # alarm at the last keyframe: not early
        _ex("B", 1, False, [], -math.inf),  # never observed
    ]
    st = early_stop_stats(execs, progress, {"paper": -500.0, "loose": {("A", "pour"): -1e9, ("B",
                                                                                             "pour"): -1e9}},
                          score="paper")
    a = st["pour"]["per_teacher"]["A"]
    assert (a["failures"], a["successes"], a["failures_detected_early"], a["failures_alarmed"]) == (2, 2, 1,
                                                                                                    1)
    assert a["keyframes_before_end"] == {"mean": 2.0, "median": 2.0, "distribution": {"2": 1}}
    assert a["false_alarms"] == 1 and a["false_alarm_rate"] == 0.5
    # paper -500: the end verdict misses trial 0 (-45), the alarm catches it but wrongly stops trial 3.
    assert a["accuracy"]["paper"] == {"end": 0.75, "online": 0.75}
    assert a["accuracy"]["loose"] == {"end": 0.5, "online": 0.5}
    b = st["pour"]["per_teacher"]["B"]
    assert (b["failures_alarmed"], b["failures_detected_early"]) == (1, 0)
    assert b["accuracy"]["loose"] == {"end": 0.5, "online": 1.0}
    o = st["pour"]["overall"]
    assert o["n"] == 6 and o["failures_detected_early"] == 1 and o["false_alarm_rate"] == 0.5
    json.dumps(st)
    with pytest.raises(DataError, match="progress"):
        early_stop_stats([_ex("C", 0, True, [-1.0], -1.0)], progress, score="paper")
    with pytest.raises(DataError, match="no judge entry"):  # the default replays the judge's running score
        early_stop_stats([_ex("B", 0, True, [-1.0], -1.0)], progress)
    # The report renders both sections and the figures are written.
    batches = [{"teacher": "A", "skill": "pour", "episodes": [
        {"trial": 0, "success": True, "any_success": True, "n_tries": 2,
         "tries": [{"success": False, "stopped_at": 1, "judged_success": False},
                   {"success": True, "stopped_at": None, "judged_success": True}]},
        {"trial": 1, "success": False, "any_success": True, "n_tries": 3,
         "tries": [{"success": True, "stopped_at": None, "judged_success": False},
                   {"success": False, "stopped_at": 0, "judged_success": False},
                   {"success": False, "stopped_at": None, "judged_success": False}]}]}]
    rs = retry_stats(batches, [_ex("A", 0, False, [], -1.0), _ex("A", 1, True, [], -1.0)])
    g = rs["pour"]["per_teacher"]["A"]
    assert g["success_within_k"] == 0.5 and g["any_try_succeeded"] == 1.0 and g["one_try_table3"] == 0.5
    assert g["first_try_online"] == 0.5 and g["first_try_run_to_end"] == 1.0
    assert g["mean_tries"] == 2.5 and g["stopped_early"] == 1
    assert g["physics_success_by_plan_kind"] == {"None": {"successes": 2, "tries": 5}}
    # With 1 try trial 0 ends at its failed try 1 and trial 1 at its successful one; with 2, the reverse.
    assert g["success_by_tries"] == [0.5, 0.5, 0.5]
    assert g["judge"] == {"tries": 5, "accepted": 1, "accepted_successful": 1, "precision": 1.0,
                          "recall": 0.5, "rejected_successes": 1}
    assert "Without early stop" not in markdown(st, rs, tries=3)
    st["pour"]["unwatched"] = ["Z"]  # a teacher whose judge has no progress thresholds is named
    text = markdown(st, rs, tries=3)
    assert "Without early stop (their judge has no progress thresholds" in text and ": Z" in text
    assert "## Online monitoring with early stop" in text and "## Retry on failure" in text
    assert "| A |" in text
    assert plot_early(st, tmp_path / "e.png").stat().st_size > 0
    assert plot_retry(rs, tmp_path / "r.png").stat().st_size > 0


def test_executions_from_results_reads_null_as_minus_infinity():
    results = {"skills": {"pour": {
        "calibrations": {"A": {"threshold": -1234.5}},
        "executions": [{"teacher": "A", "trial": 0, "pose": 1, "success": False, "log_likelihood": None,
                        "running": [], "quantities": {"executed": 0.0}},
                       {"teacher": "A", "trial": 1, "pose": 2, "success": True, "log_likelihood": -3.0,
                        "running": [-1.0, None], "quantities": {}}]}}}
    execs, calibrated = executions_from_results(results)
    assert calibrated == {("A", "pour"): -1234.5}
    assert execs[0].log_likelihood == -math.inf and execs[1].running == (-1.0, -math.inf)
    d = early_decision(execs[1].running, ProgressThreshold((-5.0,)), execs[1].log_likelihood >= -500.0)
    assert d.alarm_at == 1 and not d.early and d.lead == 0


def _judged(teacher, trial, success, running, accepted):
    entry = {"success": accepted, "margin": 0.0, "parts": {}, "failed_parts": [], "running": running}
    return Execution(teacher, "pour", trial, 1, success, -1.0, [0.0] * len(running), {}, entry)


def test_early_stop_replays_the_judges_running_score_and_verdict():
    from keylfd.study.beyond.online import judge_progress

    results = {"skills": {"pour": {"judge": {"per_teacher": {
        "A": {"progress": {"thresholds": [-2.0, -4.0], "support": [5, 5]}}, "B": {"progress": None}}}}}}
    progress = judge_progress(results)
    assert list(progress) == [("A", "pour")] and progress[("A", "pour")].at(5) == -4.0
    execs = [_judged("A", 0, False, [-1.0, -5.0, -6.0], True),  # alarm at 1, 1 keyframe before the end
             _judged("A", 1, False, [-1.0, -3.0], False),  # no alarm, the judge's end verdict catches it
             _judged("A", 2, True, [-1.0, None], True),  # None (-inf) at 1: a false alarm
             _judged("A", 3, True, [-1.0, -3.0], True)]
    st = early_stop_stats(execs, progress)
    a = st["pour"]["overall"]
    assert st["pour"]["score"] == "judge" and list(a["accuracy"]) == ["judge"]
    assert (a["failures_detected_early"], a["failures_alarmed"], a["false_alarms"]) == (1, 1, 1)
    # End verdict alone: trial 0 accepted wrongly; online: trial 0 caught, trial 2 stopped wrongly.
    assert a["accuracy"]["judge"] == {"end": 0.75, "online": 0.75}
    assert st["pour"]["executions"][0]["running"] == [-1.0, -5.0, -6.0]


def test_try_one_from_table3_is_the_executed_try_one(learned):
    from keylfd.study.trials.trial import run_trials

    _, demos, _, progress = learned
    # The default planner's Table-3 execution of trial 0 (same learning seed and scene as retry_batch's).
    batch = run_trials("expert", SKILL, demos, 1, seed=5, teacher_index=0, restarts=2)
    from keylfd.execution.planning import DEFAULT_PLANNER

    table3 = batch.by_planner[DEFAULT_PLANNER]
    low = ProgressThreshold((-1e300,))  # never alarms: try 1 would run to the end
    # accepted (one try) / rejected (the robot tries again) / the goal judge decides
    for final in (-math.inf, math.inf, None):
        ran = retry_batch("expert", 0, SKILL, demos, n_trials=1, seed=5, restarts=2, tries=2,
                          final_threshold=final, progress=low)
        reused = retry_batch("expert", 0, SKILL, demos, n_trials=1, seed=5, restarts=2, tries=2,
                             final_threshold=final, progress=low, table3=table3)
        a, b = ran["episodes"][0], reused["episodes"][0]
        assert b["tries"][0].pop("from_table3") is True
        if final is None:  # the judge's verdict is the Table-3 execution's
            assert a["tries"][0]["judged_success"] == table3[0].judge["success"]
            assert a["tries"][0]["judge"]["parts"] == table3[0].judge["parts"]
            np.testing.assert_allclose(a["tries"][0]["running"], table3[0].judge["running"], rtol=1e-9)
        expected = 1 if (final is None and a["tries"][0]["judged_success"]) or (final or 0) < 0 else 2
        assert a["n_tries"] == b["n_tries"] == expected
        for key in ("kind", "states", "keyframes", "stopped_at", "alarm_at", "success", "judged_success",
                    "seed"):
            assert a["tries"][0][key] == b["tries"][0][key], key
        np.testing.assert_allclose(a["tries"][0]["running"], b["tries"][0]["running"], rtol=1e-9)
        assert a["tries"][-1] == b["tries"][-1] or a["n_tries"] == 1
    # An execution whose recorded scores alarm is executed again (online, the arm would have stopped).
    high = ProgressThreshold((1e300,))
    again = retry_batch("expert", 0, SKILL, demos, n_trials=1, seed=5, restarts=2, tries=1,
                        final_threshold=-math.inf, progress=high, table3=table3)
    assert "from_table3" not in again["episodes"][0]["tries"][0]
