"""Trying a learned skill: plan from the perceived object, execute, monitor; stop early and retry.

The object pose comes from perceiving the scene now; the first plan is the
default planner's state path (:mod:`keylfd.execution.planning`) from the state nearest
the arm's current pose (``Skill.plan``); at every keyframe of the executed trajectory
the camera is read and perception's feature vector becomes one observation
for the goal model.  A keyframe where perception finds no object (e.g. the
arm occludes it) gives no observation and is counted as missing rather than
stopping the arm.

*Early stop* (with a :class:`keylfd.monitoring.monitor.ProgressThreshold`): after each
observation an :class:`keylfd.monitoring.monitor.EarlyMonitor` compares the running score
with the threshold for that much progress; on an alarm the arm stops there
(``keylfd.robot.STOP``).  With the skill's goal judge (the default, :mod:`keylfd.monitoring.judge`)
the running score is the judge's course in the features it watches and the thresholds are
the judge's own (learned with the skill from held-out demonstrations, :func:`learn_progress`);
with the paper's monitor (``monitor_="paper"``, or a skill without a judge) it is the goal
model's running log-likelihood (:func:`keylfd.monitoring.progress.fit_progress_threshold`).
Otherwise the verdict on all observations decides (``Skill.monitor``: the judge's, or the paper's).

*Retry*: after a monitored failure (an alarm, or a failed final verdict) the scene is
reset (``reset``: by default the arm returns to where it started) and the next plan is
tried: the next plans of :func:`keylfd.execution.planning.retry_plans` that differ from
those already tried, at most ``tries`` in all.  A success, or a try that cannot be judged
(refused trajectory, nothing observed), ends the trying.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from keylfd.execution import action
from keylfd.execution import poses
from keylfd.execution.planning import retry_plans
from keylfd.errors import DataError, KeylfdError, ObjectNotFound
from keylfd.ranges import check_int
from keylfd.monitoring.monitor import EarlyMonitor, ProgressThreshold
from keylfd.perception.features import FEATURE_NAMES
from keylfd.perception.sequence import relative_features
from keylfd.robot import STOP, Camera, Robot
from keylfd.skill import Skill

#: Names of the plan kinds in messages.
PLAN_NAMES = {"most_likely": "most likely plan", "next_best": "next-best plan", "sampled": "sampled plan"}


@dataclass(frozen=True)
class TrialResult:
    """Outcome of one try.

    Attributes
    ----------
    executed : bool
        False when the robot refused the trajectory (a pose out of reach).
    success : bool or None
        The monitor's verdict (False after an early stop); None when nothing was executed or observed.
    log_likelihood, threshold : float or None
        The paper's figures (43-D log-likelihood and log tau); after an early stop the running
        score and the progress threshold it fell below.
    n_keyframes, n_missing : int
        Keyframes of the trajectory, and those passed without an observation.
    kind : str
        The plan: "most_likely", "next_best" or "sampled" (see :func:`keylfd.execution.planning.retry_plans`).
    stopped_at : int or None
        0-based keyframe after which early stop halted the arm; None if it ran to the end.
    trajectory : object or None
        The robot-frame trajectory that was tried.
    """

    executed: bool
    success: bool | None
    log_likelihood: float | None
    threshold: float | None
    n_keyframes: int
    n_missing: int
    kind: str = "most_likely"
    stopped_at: int | None = None
    trajectory: Any = field(default=None, compare=False, repr=False)
    #: Who judged: "judge" (the goal judge: ``margin`` and ``failed_parts`` say how) or "paper".
    monitor: str = "paper"
    margin: float | None = None
    failed_parts: tuple[str, ...] = ()

    @property
    def failed(self) -> bool:
        """A monitored failure: an early-stop alarm or a verdict below the threshold."""
        return self.success is False

    def __str__(self) -> str:
        if not self.executed:
            return "not executed (a keyframe is out of reach)"
        who = "the goal judge's running score" if self.monitor == "judge" else "running log-likelihood"
        if self.stopped_at is not None:
            return (f"stopped early at keyframe {self.stopped_at + 1} of {self.n_keyframes} ({who} "
                    f"{self.log_likelihood:.1f} below {self.threshold:.1f})")
        if self.success is None:
            return f"executed, but no keyframe could be observed (of {self.n_keyframes})"
        word = "success" if self.success else "failure"
        missing = f", {self.n_missing} of {self.n_keyframes} keyframes unobserved" if self.n_missing else ""
        if self.monitor == "judge":
            failed = f", failed: {', '.join(self.failed_parts)}" if self.failed_parts else ""
            margin = "?" if self.margin is None else f"{self.margin:.2f}"
            return f"{word} (goal judge margin {margin}{failed}{missing})"
        return (f"{word} (log-likelihood {self.log_likelihood:.1f}, threshold {self.threshold:.1f}"
                f"{missing})")


@dataclass(frozen=True)
class TryOutcome:
    """All tries of one "try it" and the final outcome.

    Attributes
    ----------
    tries : tuple of TrialResult
        Every try, in order (at least one).
    max_tries : int
        How many tries were allowed.
    early_stop : bool
        Whether early stop watched the executions.
    note : str
        Why early stop was off, or why trying ended before a verdict (empty otherwise).
    """

    tries: tuple[TrialResult, ...]
    max_tries: int
    early_stop: bool
    note: str = ""

    @property
    def final(self) -> TrialResult:
        return self.tries[-1]

    @property
    def success(self) -> bool | None:
        return self.final.success

    def __str__(self) -> str:
        n = len(self.tries)
        if self.max_tries == 1:
            text = str(self.final)
        else:
            # The headline counts every try's verdict: the last one alone hides the failures before it.
            if self.success:
                head = f"success on try {n} of at most {self.max_tries}"
            else:
                verdicts = [t.success for t in self.tries]
                counts = [f"{k} {what}" for k, what in ((verdicts.count(False), "failed"),
                                                        (verdicts.count(None), "without a verdict")) if k]
                head = f"no success in {n} of at most {self.max_tries} tries ({', '.join(counts)})"
            each = "; ".join(f"try {i + 1} ({PLAN_NAMES.get(t.kind, t.kind)}): {t}"
                             for i, t in enumerate(self.tries))
            text = f"{head} — {each}"
        return text + (f" [{self.note}]" if self.note else "")


def _perceive_object(perceive: Any, camera: Camera, near: np.ndarray | None) -> np.ndarray:
    return poses.check_pose(perceive(camera.capture().cloud, near=near).box_pose, "perceived object pose")


def _plans(skill: Any, start: np.ndarray, tries: int, random_state: Any, v_avg: float,
           dt: float) -> Iterator[tuple[str, Callable[[np.ndarray], Any]]]:
    """(kind, object pose -> robot-frame trajectory) for each plan, best first, at most ``tries``."""
    yield "most_likely", lambda obj: skill.plan(obj, v_avg=v_avg, dt=dt, start_pose=start)
    if tries == 1:
        return
    first = skill.state_path(start).states
    made = 1
    # In the object frame: the object is perceived again before each try (the reset may have moved it).
    for p in retry_plans(skill, None, tries=tries, random_state=random_state, v_avg=v_avg, dt=dt):
        if made == tries:
            return
        if p.kind != "sampled" and p.path.states == first:
            continue  # already tried as the planner's path from the arm's nearest prior state
        made += 1
        # The planner's path over every prior state (not only the arm's nearest): a next-best plan here.
        kind = "next_best" if p.kind == "most_likely" else p.kind
        yield kind, lambda obj, kf=p.keyframes: action.trajectory_through(kf, obj, v_avg=v_avg, dt=dt)


def _judge_of(skill: Any, monitor_: str | None) -> Any:
    """The goal judge that decides for ``skill`` (None: the paper's monitor)."""
    return None if monitor_ == "paper" else getattr(skill, "judge", None)


def _execute(skill: Any, robot: Robot, camera: Camera, perceive: Any, kind: str, trajectory: Any,
             object_pose: np.ndarray, progress: ProgressThreshold | None,
             monitor_: str | None = None) -> TrialResult:
    """One execution, watched by an EarlyMonitor when ``progress`` is given (the judge's, with a judge)."""
    judge = _judge_of(skill, monitor_)
    who = "paper" if judge is None else "judge"
    early = None if progress is None else EarlyMonitor(skill.goal_model, progress,
                                                       threshold=skill.goal_threshold, judge=judge)
    seen: list[tuple[np.ndarray, np.ndarray]] = []
    state: dict[str, Any] = {"passed": 0, "alarm": None, "stop_at": None, "error": None}

    def observe(k: int, _robot: Any) -> Any:
        state["passed"] = k + 1
        try:
            p = perceive(camera.capture().cloud, near=object_pose[:3])
        except ObjectNotFound:
            return None
        f = np.asarray(p.features, dtype=np.float64)
        seen.append((f, poses.check_pose(p.box_pose, f"box pose at keyframe {k}")))
        if early is None:
            return None
        q = _relative(f, seen[-1][1], seen[0][1])
        try:
            if not np.isfinite(q).all():
                raise DataError(f"try it: perception gave non-finite features at keyframe {k}")
            alarm = early.check(q)
        except KeylfdError as err:
            state["error"] = err
            return STOP  # hold the arm; the error is raised once it has stopped
        if alarm.failed:
            state["alarm"], state["stop_at"] = alarm, k
            return STOP
        return None

    robot.set_compliant(False)
    report = robot.follow(trajectory, on_keyframe=observe)
    if state["error"] is not None:
        raise state["error"]
    n = len(trajectory.keyframe_index)
    if not report.executed:
        return TrialResult(False, None, None, None, n, n, kind, trajectory=trajectory)
    alarm = state["alarm"]
    if alarm is not None:
        return TrialResult(True, False, float(alarm.running), float(alarm.threshold), n,
                           state["passed"] - len(seen), kind, state["stop_at"], trajectory, who)
    if not seen:
        return TrialResult(True, None, None, None, n, n, kind, trajectory=trajectory)
    obs = np.stack([_relative(f, b, seen[0][1]) for f, b in seen])
    if not np.isfinite(obs).all():
        raise DataError("try it: perception gave non-finite features")
    verdict = skill.monitor(obs) if monitor_ is None else skill.monitor(obs, monitor_=monitor_)
    judged = getattr(verdict, "monitor", "paper") == "judge"
    return TrialResult(True, bool(verdict.success), float(verdict.log_likelihood), float(verdict.threshold),
                       n, n - len(seen), kind, trajectory=trajectory, monitor="judge" if judged else "paper",
                       margin=float(verdict.margin) if judged else None,
                       failed_parts=tuple(verdict.failed_parts) if judged else ())


def _relative(features: np.ndarray, box: np.ndarray, origin: np.ndarray) -> np.ndarray:
    if features.shape == (len(FEATURE_NAMES),):
        # As in the demonstrations: centroid and yaw relative to the first observed keyframe's box.
        return relative_features(features, box, origin)
    return features


#: Fewest goal demonstrations early stop learns its thresholds from (2 to fit, 1 held out).
MIN_EARLY_STOP_DEMOS = 3


def learn_progress(demoset: Any, skill: Any,
                   monitor_: str | None = None) -> tuple[ProgressThreshold | None, str]:
    """Early stop's progress thresholds for ``skill`` learned from ``demoset``, or None and why not.

    A skill with a goal judge uses the judge's own thresholds on its running course score
    (learned with the skill from held-out demonstrations; none when too few scores were held
    out).  With ``monitor_="paper"`` or without a judge (the paper's monitor: its running score
    is the 43-D goal model's, which the judge's thresholds do not fit): a skill that carries its thresholds
    (:meth:`keylfd.skill.Skill.fit_progress`, ``keylfd learn --early-stop``) uses those.  Otherwise
    they are learned now by :meth:`~keylfd.skill.Skill.fit_progress`: the goal sequences the
    skill learned from, held-out fits with the skill's own
    :class:`~keylfd.config.LearnConfig`.  Needs a ``keylfd.skill.Skill`` and at least
    :data:`MIN_EARLY_STOP_DEMOS` goal demonstrations.
    """
    if not isinstance(skill, Skill):
        return None, "early stop off: the learned skill has no goal model settings"
    if _judge_of(skill, monitor_) is not None:
        if skill.judge.progress is None:
            return None, "early stop off: the goal judge has no progress thresholds (too few held-out scores)"
        return skill.judge.progress, "early stop on (the goal judge's progress thresholds)"
    if skill.progress is not None:
        return skill.progress, "early stop on (the thresholds saved with the skill)"
    goals = skill.goal_sequences(demoset)
    if len(goals) < MIN_EARLY_STOP_DEMOS:
        return None, (f"early stop off: it needs at least {MIN_EARLY_STOP_DEMOS} goal demonstrations, "
                      f"have {len(goals)}")
    try:
        progress = skill.fit_progress(demoset).progress
    except KeylfdError as err:
        return None, f"early stop off: no progress thresholds could be learned ({err})"
    return progress, f"early stop on (thresholds from held-out scores of {len(goals)} goal demonstrations)"


def return_to_start(robot: Robot, start_pose: np.ndarray) -> str:
    """The default reset between tries: the held arm moves back to ``start_pose`` (shape (7,), robot
    frame)."""
    robot.set_compliant(False)
    report = robot.move_to(start_pose)
    if not getattr(report, "executed", True):
        raise DataError("try it: the arm cannot return to its start pose (out of reach)")
    return "the arm returned to its start pose"


def try_skill(skill: Any, robot: Robot, camera: Camera, perceive: Any, *, near: np.ndarray | None = None,
              v_avg: float = 0.1, dt: float = 0.01, tries: int = 1, progress: ProgressThreshold | None = None,
              early_stop_note: str = "", reset: Callable[[], str | None] | None = None,
              on_try: Callable[[int, TrialResult, bool], None] | None = None,
              random_state: int | np.random.Generator | None = 0, monitor_: str | None = None) -> TryOutcome:
    """Execute ``skill`` (a ``keylfd.skill.Skill``) on the robot, judge it, and retry after a failure.

    Parameters
    ----------
    near : array, shape (3,), optional
        Robot frame: where to look for the object.
    tries : int
        At most this many tries (each with another plan).
    progress : ProgressThreshold, optional
        Early stop's thresholds (on the goal judge's running score when the judge decides:
        :func:`learn_progress`); None turns early stop off (``early_stop_note`` says why).
    reset : callable, optional
        ``reset() -> message`` puts the scene back before a retry; default: the arm returns
        to its pose at the start (:func:`return_to_start`).
    on_try : callable, optional
        ``on_try(i, result, retrying)`` after try i (0-based), for feedback to the teacher.
    random_state
        Seeds the sampled plans.
    monitor_ : {"judge", "paper"}, optional
        Who judges: the skill's goal judge (the default when it has one) or the paper's monitor.

    Raises ObjectNotFound when the object cannot be perceived before the first try.
    """
    check_int(tries, "tries", 1)
    home = poses.check_pose(robot.ee_pose(), "end-effector pose")
    object_pose = _perceive_object(perceive, camera, near)
    start = poses.robot_to_object(object_pose, home)
    results: list[TrialResult] = []
    note = early_stop_note if progress is None else ""
    for i, (kind, make) in enumerate(_plans(skill, start, int(tries), random_state, v_avg, dt)):
        if i > 0:
            try:
                (reset or (lambda: return_to_start(robot, home)))()
                object_pose = _perceive_object(perceive, camera, near)
            except KeylfdError as err:
                note = "; ".join(s for s in (note, f"retry stopped: {err}") if s)
                break
        result = _execute(skill, robot, camera, perceive, kind, make(object_pose), object_pose, progress,
                          monitor_)
        results.append(result)
        retrying = result.failed and i + 1 < tries
        if on_try is not None:
            on_try(i, result, retrying)
        if not retrying:
            break
    return TryOutcome(tuple(results), int(tries), progress is not None, note)
