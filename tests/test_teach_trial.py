"""Trying a skill: plan from the perceived object, observe at keyframes, monitor; early stop and retry."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from _teach_fakes import FakeWorld
from scipy.spatial.transform import Rotation

from keylfd.execution import poses
from keylfd.data.demonstration import Demonstration, DemoSet
from keylfd.monitoring.progress import fit_progress_threshold
from keylfd.errors import DataError
from keylfd.monitoring.monitor import Verdict
from keylfd.perception.features import CENTROID, YAW
from keylfd.robot import STOP
from keylfd.skill import Skill
from keylfd.teach.store import Store
from keylfd.teach.trial import MIN_EARLY_STOP_DEMOS, TrialResult, TryOutcome, learn_progress, try_skill


class FakeSkill:
    def __init__(self, n_keyframes=3):
        self.n = n_keyframes
        self.planned = []
        self.monitored = []

    def plan(self, object_pose, v_avg, dt, start_pose):
        self.planned.append((object_pose, start_pose))
        return type("Traj", (), {"keyframe_index": np.arange(self.n) * 10})()

    def monitor(self, observations):
        self.monitored.append(observations)
        ll = float(-np.abs(observations).sum())
        return Verdict(ll, -1e9, ll >= -1e9)


def test_try_plans_from_perceived_object_and_monitors_keyframe_features():
    world = FakeWorld()
    world.compliant = True
    skill = FakeSkill(3)
    result = try_skill(skill, world, world, world.perceive)
    obj, start = skill.planned[0]
    np.testing.assert_allclose(obj, world.box)
    np.testing.assert_allclose(poses.object_to_robot(obj, start), world.ee, atol=1e-12)
    assert not world.compliant  # the arm is held for execution
    obs = skill.monitored[0]
    assert obs.shape == (3, 43)
    # Centroid and yaw are relative to the first observation's box (as in the demonstrations).
    expected = np.array(world.perceive(world.capture().cloud).features, dtype=float)
    expected[CENTROID], expected[YAW] = 0.0, 0.0
    np.testing.assert_allclose(obs[0], expected, atol=1e-12)
    final = result.final
    assert final.executed and result.success and final.n_missing == 0 and "success" in str(result)
    assert len(result.tries) == 1 and not result.early_stop


def test_unobservable_keyframes_are_counted_missing():
    world = FakeWorld()
    skill = FakeSkill(4)
    calls = {"n": 0}

    def flaky(cloud, near=None):
        calls["n"] += 1
        world.fail_perception = calls["n"] in (3, 5)  # keyframes 1 and 3 (call 1 is before execution)
        try:
            return world.perceive(cloud, near)
        finally:
            world.fail_perception = False

    result = try_skill(skill, world, world, flaky)
    assert skill.monitored[0].shape == (2, 43) and result.final.n_missing == 2 and "2 of 4" in str(result)


def test_refused_trajectory_is_not_judged():
    world = FakeWorld()
    world.follow = lambda traj, on_keyframe=None, execute_unreachable=False: type(
        "R", (), {"executed": False, "observations": ()})()
    skill = FakeSkill(2)
    result = try_skill(skill, world, world, world.perceive, tries=3)
    assert not result.final.executed and result.success is None and skill.monitored == []
    assert len(result.tries) == 1  # no verdict, no retry
    assert "out of reach" in str(result)


# -- early stop and retry with a learned skill ------------------------------------------------------

#: Goal states of the little skill: the scene passes through these 2-D "features" in order.
GOAL_STEPS = np.array([[0.0, 0.0], [5.0, 0.0], [5.0, 5.0], [0.0, 5.0]])
ACTION_STEPS = np.array([  # position (m) and rotation vector (rad) in the object frame
    [-0.24, 0.00, 0.30, 0.0, 2.2, 0.0], [-0.15, 0.05, 0.12, 0.3, 1.7, 0.0],
    [0.00, -0.05, 0.34, 0.0, 2.6, 0.3], [0.10, 0.00, 0.20, 0.0, 3.1, 0.0]])
WRONG = np.array([30.0, -30.0])  # nowhere near any goal state


def demoset(n: int = 6, seed: int = 0) -> DemoSet:
    rng = np.random.default_rng(seed)
    demos = []
    for _ in range(n):
        goals = GOAL_STEPS + rng.normal(0, 0.3, GOAL_STEPS.shape)
        pos = ACTION_STEPS[:, :3] + rng.normal(0, 0.005, (4, 3))
        rot = Rotation.from_rotvec(ACTION_STEPS[:, 3:] + rng.normal(0, 0.02, (4, 3)))
        demos.append(Demonstration.from_arrays(goals, np.hstack([pos, rot.as_quat(scalar_first=True)]),
                                               kind="kinesthetic", teacher="t", skill="close_box"))
    return DemoSet(demos)


@pytest.fixture(scope="module")
def learned():
    demos = demoset()
    skill = Skill.learn(demos, restarts=2, random_state=0)
    progress, note = learn_progress(demos, skill)
    assert progress is not None and "early stop on" in note
    return skill, progress


class ScriptedWorld(FakeWorld):
    """A fake arm that goes through the keyframes and honours STOP; perception follows a script.

    ``script(i, k)`` is the feature vector perceived at keyframe k of the i-th execution.
    """

    def __init__(self, script):
        super().__init__()
        self.script = script
        self.keyframe: int | None = None
        self.passed: list[int] = []  # keyframes passed, per execution
        self.moves: list[np.ndarray] = []

    def follow(self, trajectory, on_keyframe=None, execute_unreachable=False):
        self.followed.append(trajectory)
        obs, stopped = [], False
        for k, i in enumerate(trajectory.keyframe_index):
            self.ee = trajectory.poses()[i]
            self.keyframe = k
            obs.append(on_keyframe(k, self))
            if obs[-1] is STOP:
                stopped = True
                break
        self.keyframe = None
        self.passed.append(len(obs))
        return type("Report", (), {"observations": tuple(obs), "executed": True, "stopped_early": stopped})()

    def move_to(self, pose, speed=0.2):
        self.moves.append(np.array(pose))
        self.ee = np.array(pose)
        return type("Report", (), {"executed": True})()

    def perceive(self, cloud, near=None):
        p = super().perceive(cloud, near)
        if self.keyframe is not None:
            p.features = self.script(len(self.followed) - 1, self.keyframe)
        return p


def good(k: int) -> np.ndarray:
    return GOAL_STEPS[min(k, len(GOAL_STEPS) - 1)] + 0.05


def goes_wrong_at(bad_keyframe: int, good_executions: tuple[int, ...] = ()):
    return lambda i, k: good(k) if i in good_executions or k < bad_keyframe else WRONG


def test_early_stop_stops_the_arm_at_the_alarm_keyframe(learned):
    skill, progress = learned
    world = ScriptedWorld(goes_wrong_at(1))
    result = try_skill(skill, world, world, world.perceive, progress=progress, tries=1)
    t = result.final
    assert world.passed == [2]  # the arm stopped after keyframe 1, its trajectory has more
    assert len(world.followed[0].keyframe_index) > 2
    assert t.stopped_at == 1 and t.failed and t.log_likelihood < t.threshold == progress.at(1)
    assert "stopped early at keyframe 2" in str(result) and result.early_stop
    # Without early stop the same wrong observations run to the end and the final verdict fails.
    world = ScriptedWorld(goes_wrong_at(1))
    result = try_skill(skill, world, world, world.perceive, progress=None, early_stop_note="early stop off")
    assert world.passed == [len(world.followed[0].keyframe_index)] and result.final.stopped_at is None
    assert result.final.failed and result.final.log_likelihood < skill.goal_threshold
    assert "early stop off" in str(result)


def test_good_observations_raise_no_alarm(learned):
    skill, progress = learned
    world = ScriptedWorld(lambda i, k: good(k))
    result = try_skill(skill, world, world, world.perceive, progress=progress, tries=3)
    assert result.success and len(result.tries) == 1
    assert world.passed == [len(world.followed[0].keyframe_index)]
    assert world.moves == []  # nothing to reset


def test_retry_tries_other_plans_until_a_success(learned):
    skill, progress = learned
    world = ScriptedWorld(goes_wrong_at(2, good_executions=(1,)))
    resets, told = [], []
    result = try_skill(skill, world, world, world.perceive, progress=progress, tries=3,
                       reset=lambda: resets.append(world.ee.copy()) or "reset",
                       on_try=lambda i, r, again: told.append((i, r.success, again)))
    assert result.success and [t.success for t in result.tries] == [False, True]
    assert len(world.followed) == 2 and len(resets) == 1  # stopped retrying after the success
    assert told == [(0, False, True), (1, True, False)]
    assert result.tries[0].kind == "most_likely" and result.tries[1].kind in ("next_best", "sampled")
    a, b = (t.poses() for t in world.followed)
    assert a.shape != b.shape or not np.allclose(a, b, atol=1e-4)  # another plan
    assert "success on try 2 of at most 3" in str(result)


@pytest.mark.parametrize("k", [2, 4])
def test_retry_respects_the_number_of_tries_and_resets_the_arm(learned, k):
    skill, progress = learned
    world = ScriptedWorld(goes_wrong_at(1))
    home = world.ee.copy()
    result = try_skill(skill, world, world, world.perceive, progress=progress, tries=k, random_state=3)
    assert len(result.tries) == k and len(world.followed) == k and not result.success
    assert all(t.stopped_at == 1 for t in result.tries)
    # The default reset: the arm returns to where it started before every retry.
    assert len(world.moves) == k - 1 and all(np.allclose(m, home) for m in world.moves)
    # Every try is another plan: planned keyframes pairwise different.
    keys = [t.trajectory.keyframe_poses().round(5).tobytes() for t in result.tries]
    assert len(set(keys)) == k
    assert f"no success in {k} of at most {k} tries ({k} failed)" in str(result)


def test_the_headline_counts_every_verdict_not_only_the_last():
    # The case: two tries judged failures, the third unobservable; not "no verdict after 3 tries".
    failed = TrialResult(True, False, -900.0, -500.0, 4, 0)
    unseen = TrialResult(True, None, None, None, 4, 4, kind="sampled")
    text = str(TryOutcome((failed, failed, unseen), 3, True))
    assert text.startswith("no success in 3 of at most 3 tries (2 failed, 1 without a verdict) — ")
    assert text.count("failure (log-likelihood -900.0") == 2 and "no keyframe could be observed" in text
    assert str(TryOutcome((failed, TrialResult(True, True, -300.0, -500.0, 4, 0)), 3, True)).startswith(
        "success on try 2 of at most 3 — try 1 (most likely plan): failure")


def test_bad_tries_are_refused(learned):
    skill, _ = learned
    world = ScriptedWorld(goes_wrong_at(1))
    with pytest.raises(DataError, match="tries"):
        try_skill(skill, world, world, world.perceive, tries=0)


def test_progress_is_the_judges_own_with_a_judge(learned):
    skill, progress = learned
    assert skill.judge is not None and skill.judge.progress is not None
    # With a goal judge: the judge's thresholds on its running course score, whatever the demonstrations.
    got, note = learn_progress(demoset(MIN_EARLY_STOP_DEMOS - 1), skill)
    assert got == skill.judge.progress == progress and "goal judge" in note
    judge_less = dataclasses.replace(skill, judge=dataclasses.replace(skill.judge, progress=None))
    got, note = learn_progress(demoset(), judge_less)
    assert got is None and "no progress thresholds" in note
    # The paper's monitor watches the 43-D running score: the judge's thresholds are not its.
    got, note = learn_progress(demoset(), skill, monitor_="paper")
    assert got is not None and got != skill.judge.progress and "goal judge" not in note


def test_progress_needs_three_goal_demonstrations_and_a_skill(learned):
    skill, _ = learned
    skill = dataclasses.replace(skill, judge=None)  # the paper's monitor: thresholds on the 43-D score
    few = demoset(MIN_EARLY_STOP_DEMOS - 1)
    progress, note = learn_progress(few, skill)
    assert progress is None and "at least 3 goal demonstrations, have 2" in note
    assert learn_progress(demoset(), "not a skill")[0] is None
    # The thresholds are those of fit_progress_threshold with the skill's settings.
    demos = demoset()
    progress, _ = learn_progress(demos, skill)
    again = fit_progress_threshold(demos.goal_sequences(include_goal_only=True), restarts=2, random_state=0)
    assert progress == again
    # A skill that carries its thresholds uses them, whatever the demonstrations at hand.
    saved = skill.fit_progress(demos)
    progress, note = learn_progress(few, saved)
    assert progress == saved.progress and "saved with the skill" in note


def test_the_paper_monitor_stays_selectable(learned):
    skill, _ = learned
    world = ScriptedWorld(lambda i, k: good(k))
    judged = try_skill(skill, world, world, world.perceive, tries=1).final
    assert judged.monitor == "judge" and judged.margin is not None and "goal judge margin" in str(judged)
    world = ScriptedWorld(lambda i, k: good(k))
    paper = try_skill(skill, world, world, world.perceive, tries=1, monitor_="paper").final
    assert paper.monitor == "paper" and paper.margin is None and "log-likelihood" in str(paper)
    assert paper.log_likelihood == judged.log_likelihood  # the same observations, both monitors' figures


def test_session_try_it_gives_feedback_on_each_try(learned):
    from keylfd.teach.session import Session

    skill, progress = learned
    world = ScriptedWorld(goes_wrong_at(1, good_executions=(2,)))
    store = Store(":memory:")
    seen_demos = []
    session = Session(world, world, store, skills=("close_box",), perceive=world.perceive,
                      learner=lambda demos: skill, tries=3,
                      progress_learner=lambda demos, s: (seen_demos.append(len(demos))
                                                         or (progress, "early stop on")))
    told: list[str] = []
    session.notify = told.append
    for cmd in ("let's begin the experiment", "let's learn a new skill", "start here", "end here"):
        assert session.handle(cmd).ok
    fb = session.handle("learn")
    assert fb.ok and "early stop on" in fb.message and seen_demos == [1]
    fb = session.handle("try it")
    assert fb.ok and "tried close_box: success on try 3 of at most 3" in fb.message
    assert len(told) == 3 and told[0].startswith("try 1 of 3: stopped early") and "resetting" in told[0]
    assert told[2].startswith("try 3 of 3: success")
    assert len(world.moves) == 2  # no reset_scene given: the arm went back to its start pose
    # Early stop off, one try: the wrong observations run to the end.
    session.tries, session.early_stop = 1, False
    world.script = goes_wrong_at(1)
    fb = session.handle("try it")
    assert fb.ok and "failure" in fb.message and "early stop off" in fb.message and len(told) == 4
    assert world.passed[-1] == len(world.followed[-1].keyframe_index)


def test_session_without_enough_goal_demonstrations_has_no_early_stop(learned):
    from keylfd.teach.session import Session

    skill, _ = learned
    skill = dataclasses.replace(skill, judge=None)  # as learned from one demonstration: no goal judge
    world = ScriptedWorld(goes_wrong_at(1))
    session = Session(world, world, Store(":memory:"), skills=("close_box",), perceive=world.perceive,
                      learner=lambda demos: skill, tries=2)
    for cmd in ("let's begin the experiment", "let's learn a new skill", "start here", "end here"):
        assert session.handle(cmd).ok
    fb = session.handle("learn")
    assert "early stop off: it needs at least 3 goal demonstrations, have 1" in fb.message
    fb = session.handle("try it")
    assert fb.ok and len(world.passed) == 2
    assert world.passed == [len(t.keyframe_index) for t in world.followed]
    assert "early stop off" in fb.message


def test_teach_cli_flags():
    from keylfd.cli import build_parser

    args = build_parser().parse_args(["teach", "--tries", "5", "--no-early-stop"])
    assert args.tries == 5 and args.early_stop is False
    args = build_parser().parse_args(["teach"])
    assert args.tries == 3 and args.early_stop is True
    with pytest.raises(SystemExit):
        build_parser().parse_args(["teach", "--tries", "0"])


def test_wrong_observations_stop_the_arm_before_the_error_is_raised(learned):
    skill, progress = learned
    world = ScriptedWorld(lambda i, k: np.zeros(3))  # the goal model expects 2-D observations
    with pytest.raises(DataError, match=r"shape \(p, 2\)"):
        try_skill(skill, world, world, world.perceive, progress=progress)
    assert world.passed == [1]


def test_a_failed_reset_ends_the_retries_and_says_why(learned):
    skill, progress = learned
    world = ScriptedWorld(goes_wrong_at(1))

    def reset():
        raise DataError("the box fell off the table")

    result = try_skill(skill, world, world, world.perceive, progress=progress, tries=3, reset=reset)
    assert len(result.tries) == 1 and "retry stopped: the box fell off the table" in str(result)


def test_early_stop_turned_on_later_uses_the_demonstrations_the_skill_was_learned_from(learned):
    from keylfd.teach.session import Session

    skill, progress = learned
    world = ScriptedWorld(goes_wrong_at(1))
    fitted = []
    session = Session(world, world, Store(":memory:"), skills=("close_box",), perceive=world.perceive,
                      learner=lambda demos: skill, tries=1, early_stop=False,
                      progress_learner=lambda demos, s: (fitted.append(len(demos))
                                                         or (progress, "early stop on")))
    for cmd in ("let's begin the experiment", "let's learn a new skill", "start here", "end here", "learn",
                "start here", "end here"):
        assert session.handle(cmd).ok
    assert fitted == []  # early stop off: nothing fitted at "learn"
    session.early_stop = True
    fb = session.handle("try it")
    assert fb.ok and fitted == [1] and "stopped early at keyframe 2" in fb.message and world.passed == [2]
