"""Robot trials (paper Sec. 6.2-6.3, Table 3): execute a teacher's learned skill, monitor it, judge physics.

Each trial builds a fresh world with the skill's scene at the trial's object
pose (poses cycle 1, 2, 3, 1, 2, ... with seeded jitter), perceives the object
(the action model's frame), plans Alg. 1's trajectory from the arm's current
pose, and follows it.  At every action keyframe the camera is read and the
teacher's goal model gets one observation (goal vector relative to the first
keyframe's box, :class:`~keylfd.study.collect.tracking.TrackingPerceiver`); a keyframe
at which the object cannot be perceived gives no observation.  The robot looks
at its last keyframe as a teacher's "end here" was looked at: after waiting
until the scene has come to rest (:func:`keylfd.study.collect.watching.wait_for_result`),
through the same camera and self-mask.  An execution in which the object is
seen at no keyframe gets the verdict ``NOT_OBSERVED`` (judged failed, counted
in monitoring like any other), not an error.  After the arm
has held its last pose for the skill's settle time, the scene's physics
predicate alone says whether the trial succeeded.  Nothing here sees the
outcome before the execution is over.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from keylfd.execution import planning as planners
from keylfd.data.demonstration import DemoSet
from keylfd.errors import KeylfdError, ObjectNotFound
from keylfd.perception.box import wrap_turn
from keylfd.perception.features import FEATURE_NAMES
from keylfd.sim.expert import SETTLE_SECONDS, prepare_hand, settle
from keylfd.sim.scenes import make_scene
from keylfd.sim.world import World
from keylfd.robot import STOP
from keylfd.skill import Skill
from keylfd.study.seeds import SKILL_CODES, derived_seed
from keylfd.study.trials.monitoring import UNOBSERVED_JUDGE, Execution, judge_entry
from keylfd.study.collect.tracking import TrackingPerceiver, yaw_of
from keylfd.study.collect.watching import wait_for_result
from keylfd.execution.trajectory import Trajectory

N_FEATURES = len(FEATURE_NAMES)


#: The monitor's verdict on an execution in which the object was never observed.
NOT_OBSERVED = "failed: object not observed"
#: ... and on one whose plan never ran (unreachable), so that no keyframe was reached to look at.
NOT_EXECUTED = "failed: not executed, no keyframe observed"
#: Object pose of trial k: 1, 2, 3, 1, 2, ...
TRIAL_POSES = (1, 2, 3)
#: Execution speeds of the planned trajectory (m/s, rad/s).
V_AVG = 0.12
ANGULAR_SPEED = 0.8


def trial_pose(k: int) -> int:
    return TRIAL_POSES[k % len(TRIAL_POSES)]


@dataclass
class TrialBatch:
    """One teacher's trials of one skill: the executions and per-trial notes and timings."""

    teacher: str
    skill: str
    executions: list[Execution] = field(default_factory=list)
    notes: list[dict] = field(default_factory=list)
    learn_seconds: float = 0.0
    #: Per execution, array shape (n, 43): what the goal model was given (for re-analysis, not in
    #: results.json).
    observations: list[np.ndarray] = field(default_factory=list)
    #: The same scenes executed with every planner of :data:`keylfd.execution.planning.PLANNERS`
    #: (``"alg1"`` is ``executions``); a planner whose state path and keyframes equal another's shares its
    #: execution (same physics).
    by_planner: dict[str, list[Execution]] = field(default_factory=dict)
    #: The learned skill (None if learning failed): its goal model also judges the monitoring benchmark.
    model: Skill | None = None


def learn_skill(demos: DemoSet, restarts: int, seed: int, goal_ridge: float | str = "auto") -> Skill:
    """The teacher's skill from their demonstrations (goal model from all of them, as the paper)."""
    return Skill.learn(demos, goal_from="all", restarts=restarts, random_state=seed, goal_ridge=goal_ridge)


#: ``plan(model, object_pose) -> Trajectory``: the robot-frame trajectory to execute for a perceived object.
Planner = Callable[[Skill, np.ndarray], Trajectory]
#: ``watch(k, features) -> stop?``: sees each keyframe's goal vector (None when unobservable) as it comes.
Watcher = Callable[[int, "np.ndarray | None"], bool]


def planner_named(name: str) -> Planner:
    """``plan(model, object_pose)`` with planner ``name`` over every prior state, at trial speeds.

    Over every prior state: where the arm waits does not matter for these skills (the paper's
    optional nearest-prior-state rule picks a final state for some poses).
    """
    planners.check_planner(name)

    def plan(model: Skill, object_pose: np.ndarray) -> Trajectory:
        return model.plan(object_pose, v_avg=V_AVG, dt=0.01, angular_speed=ANGULAR_SPEED, planner=name)
    return plan


#: Alg. 1 (the paper's Table 3 column).
plan_most_likely = planner_named("alg1")

#: The study's robot plans with the library's default planner (Table 3's paper column keeps Alg. 1).
plan_default = planner_named(planners.DEFAULT_PLANNER)


@dataclass(frozen=True)
class TrialOutcome:
    """One execution: the physics' verdict and everything the robot saw and did.

    Attributes
    ----------
    success : bool or None
        The scene's physics predicate after the arm has held its last pose for the settle time
        (None when the trial was run with ``judge=False``).
    log_likelihood : float
        Goal-model log-likelihood of ``observations`` (``-inf`` when there are none).
    running : tuple of float
        Running log-likelihood after each observation.
    quantities : dict of str -> float
        The predicate's measured quantities and ``executed``, ``n_keyframes``, ``n_unobserved``.
    observations : array, shape (n, 43)
        The goal vectors the monitor saw (unobservable keyframes left out).
    object_pose : array, shape (7,) or None
        The perceived object pose (robot frame) the plan was made for; None if not found.
    trajectory : Trajectory or None
        What was planned (robot frame).
    stopped_at : int or None
        The keyframe after which ``watch`` stopped the execution.
    true_object_pose : array, shape (7,) or None
        The simulator's object pose before the arm moved (read only with ``judge=True``, for the
        report's failure causes; the robot never sees it).
    verdict : str or None
        ``NOT_OBSERVED`` when the object was seen at no keyframe (or not found before the motion),
        ``NOT_EXECUTED`` when the plan never ran (no keyframe reached): the monitor's verdict is
        then "failed" without a likelihood (``log_likelihood`` is -inf); None when the goal model
        judged the observations.
    judge : dict or None
        The skill's goal judge on ``observations`` (:func:`keylfd.study.trials.monitoring.judge_entry`;
        judged failed when nothing was observed); None without a skill or a judge.
    final_world : World or None
        With ``keep_world=True``: the World as the execution left it, its renderer freed, so that the
        physics predicate can be read after the fact (``final_world.outcome()``, the self-improvement
        audit once practice is over) instead of running the same execution again; None otherwise.
    """

    success: bool | None
    log_likelihood: float
    running: tuple[float, ...]
    quantities: dict
    observations: np.ndarray
    object_pose: np.ndarray | None = None
    trajectory: Trajectory | None = None
    stopped_at: int | None = None
    true_object_pose: np.ndarray | None = None
    verdict: str | None = None
    judge: dict | None = None
    final_world: World | None = field(default=None, repr=False, compare=False)


def run_trial(skill_model: Skill | None, skill: str, pose: int, seed: int, plan: Planner = plan_most_likely,
              watch: Watcher | None = None, judge: bool = True, keep_world: bool = False) -> TrialOutcome:
    """Execute once from ``pose`` in a fresh world; the physics alone judges the result.

    ``plan`` makes the trajectory for the perceived object (``plan(skill_model, object_pose)``;
    with ``skill_model=None`` nothing is monitored: ``log_likelihood`` is ``-inf`` and the
    observations are kept for goal models to score later); ``watch`` may stop the
    execution after any keyframe (online monitoring).  The predicate is read once, at
    the end, and not at all with ``judge=False`` (``success`` is then None and
    ``quantities`` holds only what the robot knows): for a learner that must not see it.
    ``keep_world`` keeps the World in ``final_world`` (nothing steps it after the settle time).
    """
    world = World(make_scene(skill, pose, seed=derived_seed(seed, 1)), seed=derived_seed(seed, 2))
    try:
        prepare_hand(world)
        perceiver = TrackingPerceiver()
        perceiver.expect_placement(skill, pose)
        truth = np.asarray(world.object_pose(), dtype=np.float64) if judge else None
        obs: list[np.ndarray | None] = []
        try:
            object_pose = perceiver(world.capture().cloud).box_pose
        except ObjectNotFound:
            object_pose = None
        report = traj = None
        stopped: int | None = None
        if object_pose is not None:
            traj = plan(skill_model, object_pose)

            last_keyframe = len(traj.keyframe_index) - 1

            def observe(k: int, w):  # noqa: ANN202 - None or robot.STOP
                nonlocal stopped
                if k == 0:
                    perceiver.new_origin()
                if k == last_keyframe:
                    wait_for_result(w)  # looked at as the teacher's "end here" was: the scene at rest
                try:
                    obs.append(np.asarray(perceiver(w.capture().cloud, near=object_pose[:3]).features,
                                          dtype=np.float64))
                except ObjectNotFound:
                    obs.append(None)
                if watch is not None and watch(k, obs[-1]):
                    stopped = k
                    return STOP
                return None

            report = world.follow(traj, on_keyframe=observe)
            settle(world, SETTLE_SECONDS[skill])
        outcome = world.outcome() if judge else None
        seen = [o for o in obs if o is not None]
        judged = None
        if seen and skill_model is not None:
            verdict = skill_model.monitor(np.stack(seen))
            ll, running = float(verdict.log_likelihood), tuple(verdict.running)
            judged = judge_entry(verdict, () if skill_model.judge is None else
                                 skill_model.judge.running(np.stack(seen)))
        else:  # never seen: the goal model has nothing to accept, the robot judges it failed
            ll, running = -math.inf, ()
            if skill_model is not None and skill_model.judge is not None:
                judged = dict(UNOBSERVED_JUDGE)
        q = dict(outcome.quantities) if outcome is not None else {}
        q.update(executed=float(bool(report is not None and report.executed)), n_keyframes=float(len(obs)),
                 n_unobserved=float(len(obs) - len(seen)), object_observed=float(bool(seen)))
        if truth is not None and object_pose is not None:
            q.update(pose_error_quantities(object_pose, truth))
        return TrialOutcome(None if outcome is None else bool(outcome.success), ll, running, q,
                            np.stack(seen) if seen else np.zeros((0, N_FEATURES)), object_pose, traj, stopped,
                            truth,
                            None if seen else NOT_OBSERVED if (object_pose is None or obs) else NOT_EXECUTED,
                            judged, world if keep_world else None)
    finally:
        world.close()  # the renderer only: a kept World can still be read


def pose_error_quantities(perceived: np.ndarray, true: np.ndarray) -> dict[str, float]:
    """Perceived minus true object pose (robot frame): x, y in m, yaw in degrees wrapped to (-180, 180]."""
    dyaw = float(np.degrees(wrap_turn(yaw_of(perceived) - yaw_of(true))))
    return {"pose_error_x_m": float(perceived[0] - true[0]), "pose_error_y_m": float(perceived[1] - true[1]),
            "pose_error_yaw_deg": dyaw}


def plan_quantities(model: Skill, states: tuple[int, ...]) -> dict[str, float]:
    """How a plan relates to the demonstrations: common states it skips, its length (for failure causes)."""
    n = model.action_model.n_states
    common = planners.common_states(model.info, n)
    return {"plan_n_keyframes": float(len(states)),
            "plan_skipped_common_states": float(len(set(common) - set(states))),
            "demo_typical_length": float(planners.typical_length(model.info, n))}


#: The study's planners: the paper's Alg. 1 (Table 3) and the library's default (the others:
#: benchmarks/planners.py).
STUDY_PLANNERS: tuple[str, ...] = tuple(dict.fromkeys(("alg1", planners.DEFAULT_PLANNER)))


def run_trials(teacher: str, skill: str, demos: DemoSet, n_trials: int, seed: int, teacher_index: int,
               restarts: int = 10, planner_names: tuple[str, ...] = STUDY_PLANNERS,
               goal_ridge: float | str = "auto") -> TrialBatch:
    """Learn ``teacher``'s ``skill`` from ``demos``; execute it ``n_trials`` times with each planner.

    ``executions`` are Alg. 1's (the paper's Table 3); ``by_planner`` holds every planner's, each trial k
    in the same scene (seed) for all planners.  Planners whose state paths and keyframe rules coincide
    share one execution: the same scene and trajectory give the same physics.
    Seeds depend on (seed, teacher_index, skill, trial) only, never on the order work is done in.
    """
    batch = TrialBatch(teacher, skill)
    t0 = time.perf_counter()
    code = SKILL_CODES[skill]
    try:
        model = learn_skill(demos, restarts, derived_seed(seed, teacher_index, code, 99), goal_ridge)
    except KeylfdError as err:
        batch.notes.append({"trial": None, "pose": None, "success": None, "seconds": 0.0,
                            "error": f"learning failed: {err}"})
        model = None
    batch.learn_seconds = time.perf_counter() - t0
    names = tuple(dict.fromkeys(("alg1", *planner_names)))
    batch.by_planner = {name: [] for name in names}
    batch.model = model
    for k in range(n_trials):
        pose = trial_pose(k)
        t1 = time.perf_counter()
        trial_seed = derived_seed(seed, teacher_index, code, 100 + k)
        done: dict[tuple | None, tuple] = {}
        spent: dict[str, float] = {}  # wall seconds per planner (0 when it shared another's execution)
        for name in names:
            t2 = time.perf_counter()
            missing = None  # what the robot lacks to move: nothing learned, or no path for this planner
            if model is None:
                key, missing = None, "learned"
            else:
                try:  # one execution per state path and keyframe rule (the means or demonstrated ones)
                    states = model.state_path(planner=name).states
                    key = (planners.KEYFRAMES[name], states)
                except KeylfdError:
                    key, missing = ("no path", name), "planned"
            # nothing moves: the physics judges the untouched scene
            if key not in done and missing is not None:
                success, ll, running, q = untouched(skill, pose, trial_seed)
                unjudged = None if model is None or model.judge is None else dict(UNOBSERVED_JUDGE)
                done[key] = (success, ll, running, {**q, missing: 0.0}, np.zeros((0, N_FEATURES)), unjudged)
            elif key not in done:
                t = run_trial(model, skill, pose, trial_seed, plan=planner_named(name))
                q = {**t.quantities, **plan_quantities(model, states)}
                done[key] = (t.success, t.log_likelihood, t.running, q, t.observations, t.judge)
            spent[name] = time.perf_counter() - t2
            success, ll, running, q, seen, judged = done[key]
            batch.by_planner[name].append(Execution(teacher, skill, k, pose, success, ll, running, dict(q),
                                                    judged))
            if name == "alg1":
                batch.observations.append(seen)
                batch.executions.append(batch.by_planner[name][-1])
        batch.notes.append({"trial": k, "pose": pose, "success": batch.executions[-1].success,
                            "seconds": time.perf_counter() - t1, "planner_seconds": spent})
    return batch


def untouched(skill: str, pose: int, seed: int) -> tuple[bool, float, tuple[float, ...], dict]:
    """(success, log-likelihood, running, quantities) of trial ``seed``'s scene when the robot does not move.

    Physics judges the scene as it stands (``executed`` = 0 in the quantities); nothing was observed.
    """
    world = World(make_scene(skill, pose, seed=derived_seed(seed, 1)), seed=derived_seed(seed, 2),
                  camera=False)
    try:
        out = world.outcome()
        return bool(out.success), -math.inf, (), {**out.quantities, "executed": 0.0}
    finally:
        world.close()
