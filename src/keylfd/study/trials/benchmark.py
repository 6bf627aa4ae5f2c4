"""The monitoring benchmark (issue 11): every goal model judges the same executions, labelled by physics.

Table 3's monitoring figure depends on how often a teacher's own plan happens
to work.  The benchmark does not: for each skill and object pose it executes
a fixed, balanced set of plans — the scripted expert
(:mod:`keylfd.sim.expert`) and variants of its keyframes that fail the way a
real robot does — and asks every teacher's goal model whether each succeeded.

Variants (:data:`VARIANTS`; object-frame keyframes of the expert, changed):

close_box
    ``expert``; ``low_arc`` (the expert without clearance: a straight move from
    low under the lid to over the box catches the back wall, pushing or
    tilting the box); ``short_push`` (the lid pushed only part way, not past
    vertical, then the hand retreats: the lid falls back open);
    ``half_open`` (the push stops part way and the hand stays there, holding
    the lid half open); ``nudged``, a near miss (the expert closes the lid,
    then on its way out pushes the box :data:`NUDGE` = 5 cm along the table
    from behind: the lid is shut and the box upright, but it moved more than
    the predicate's 3 cm).  A lid left a few degrees open is no plan variant:
    pushed past vertical, the lid falls shut under gravity ahead of the hand,
    and a hand cannot hold it open from behind.
pour
    ``expert``; ``no_tilt`` (the cup goes over the bowl upright and back);
    ``small_tilt`` (30°: too little for the beans to run); ``beside`` (the
    full pour, 25 cm short of the bowl); ``rim``, a near miss (the full pour
    moved so that the stream lands on the bowl's far rim: the expert's
    stream crosses the rim's height :data:`STREAM_AHEAD` = 6 cm ahead of the
    tool point, so the pour moves half the bowl's width minus that; part of
    the beans falls in, the rest outside).

Each execution runs exactly as a Table-3 trial (:func:`keylfd.study.trials.trial.run_trial`:
a fresh world at the pose with the trial's seeded jitter, the object perceived,
the plan placed in the *perceived* object frame, the object observed at every
keyframe by the same perceiver, the physics predicate read after settling).
The label is the predicate's outcome, never the variant's intent: a failure
variant that happens to succeed is a success.  Per pose,
:data:`RUNS_PER_FAILURE` = 2 runs of each failure variant and as many expert
runs, each with its own scene jitter, so the intended split is balanced:
16 executions per pose, 48 per skill.

Scores: each teacher's goal model (the one monitoring their Table-3 trials)
gives log P(Q; M_G) of every execution's observations (``-inf`` for an
execution in which the object was never observed: judged failed).  Per
teacher: the ROC AUC of that score for success against failure (ties count
one half; None unless both outcomes occur), and the accuracy with the paper's
log tau = -500 and with the teacher's calibrated tau_c.  Overall: the median
per-teacher AUC and the accuracies pooled over all teachers' judgements.
``auc_per_keyframe`` (diagnostic) is the AUC of the log-likelihood divided by
the number of observation keyframes: the failure variants that stop early
have fewer keyframes, and a sum of per-keyframe log densities is higher for
fewer terms; the gap between the two AUCs shows how much of the ranking that is.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from keylfd.execution import poses
from keylfd.monitoring.monitor import GOAL_THRESHOLD
from keylfd.sim import expert
from keylfd.sim.scenes import close_box, pour
from keylfd.study.crossval.thresholds import json_float
from keylfd.study.trials.trial import ANGULAR_SPEED, TRIAL_POSES, V_AVG, run_trial
from keylfd.study.seeds import SKILL_CODES, derived_seed
from keylfd.study.parallel import map_tasks, quiet_worker
from keylfd.execution.trajectory import Trajectory, spline

#: How far (m) the near miss ``nudged`` pushes the box past touching its back wall: the predicate
#: allows 3 cm (:data:`keylfd.sim.scenes.close_box.MAX_SHIFT`).
NUDGE = 0.05
#: Where the expert's bean stream crosses the height of the bowl's rim, ahead of the tool point
#: along the direction the cup's opening turns to (m): 5.8-6.2 cm at the three poses (bean
#: centres followed through an expert pour per pose, 1 cm spread).
STREAM_AHEAD = 0.06
#: Expert keyframe options per variant (module docstring); "stop_x" / "hold": :func:`close_box_stopped`,
#: "nudge": :func:`close_box_nudged`.
VARIANTS: dict[str, dict[str, dict[str, Any]]] = {
    "close_box": {"expert": {}, "low_arc": {"clearance": False}, "short_push": {"stop_x": -0.20},
                  "half_open": {"stop_x": -0.15, "hold": True}, "nudged": {"nudge": NUDGE}},
    "pour": {"expert": {}, "no_tilt": {"tilt_deg": 0.0}, "small_tilt": {"tilt_deg": 30.0},
             "beside": {"back": 0.25},
             # "back" < 0 moves the pour forward: the stream, STREAM_AHEAD in front, onto the far rim.
             "rim": {"back": STREAM_AHEAD - float(pour.BOWL_SIZE[0]) / 2}},
}
#: Runs of each failure variant per pose (each with its own scene jitter); as many expert runs in all.
RUNS_PER_FAILURE = 2
#: Seed offset of benchmark executions in derived seeds (trials use 100 + k).
SEED_OFFSET = 700


def close_box_stopped(stop_x: float, hold: bool = False) -> np.ndarray:
    """The expert's close_box keyframes up to the lid push, which ends at box x = ``stop_x`` (m), then up.

    Object frame.  The expert pushes forward to x = -0.08 and then over the box; stopping
    the push earlier leaves the lid short of vertical.  ``hold``: the hand stays where the
    push ended (holding the lid) instead of moving up.
    """
    kf = expert.close_box_keyframes()
    offset = np.asarray(expert.close_box.object_offset())
    push = kf[2].copy()
    push[0] = stop_x - offset[0]
    up = push.copy()
    up[2] += 0.15
    return np.vstack([kf[:2], push] if hold else [kf[:2], push, up])


def close_box_nudged(nudge: float) -> np.ndarray:
    """The expert's close_box keyframes, then the box pushed ``nudge`` (m) along the table from behind.

    Object frame.  After the expert's retreat the hand goes back over the hinge, down behind the
    box to 5 cm above the table, forward until its fingertips (their front ~1.2 cm ahead of the
    tool point) have gone ``nudge`` past the back wall's plane, and back 4 cm.  The lid stays shut:
    the push is low on the wall, under the hinge.
    """
    kf = expert.close_box_keyframes()
    offset = np.asarray(close_box.object_offset())
    rot = kf[-1, 3:]
    wall = -close_box.SIZE[0] / 2 - 0.012  # tool-point x (box coordinates) at first contact

    def at(x: float, z: float) -> np.ndarray:
        return np.concatenate([np.subtract([x, 0.0, z], offset), rot])

    behind = [at(-0.22, 0.35), at(-0.22, 0.05)]
    return np.vstack([kf, *behind, at(wall + nudge, 0.05), at(wall + nudge - 0.04, 0.05)])


def variant_keyframes(skill: str, variant: str) -> np.ndarray:
    """Object-frame keyframes (K, 7) of one benchmark variant."""
    options = dict(VARIANTS[skill][variant])
    if "stop_x" in options:
        return close_box_stopped(float(options["stop_x"]), bool(options.get("hold", False)))
    if "nudge" in options:
        return close_box_nudged(float(options["nudge"]))
    return expert.expert_keyframes(skill, **options)


def variant_plan(skill: str, variant: str, reference: np.ndarray):
    """A run_trial planner that places the variant's keyframes at the perceived object pose.

    Splined at the trials' speeds; for the symmetric closed hand, the finger yaw nearer
    ``reference`` (the arm's start pose, (7,)) as the expert chooses it.
    """
    keyframes = variant_keyframes(skill, variant)

    def plan(_model: Any, object_pose: np.ndarray) -> Trajectory:
        kf = expert.facing(skill, keyframes, object_pose, reference)
        placed = poses.object_to_robot(object_pose, kf)
        return spline(placed, v_avg=V_AVG, dt=0.01, angular_speed=ANGULAR_SPEED, frame="robot")

    return plan


@dataclass(frozen=True)
class BenchmarkRun:
    """One benchmark execution: what was planned, what physics said, what the robot saw."""

    skill: str
    pose: int
    index: int
    variant: str
    success: bool
    observations: np.ndarray
    quantities: dict = field(default_factory=dict)


def benchmark_items(skills: Sequence[str], seed: int) -> list[tuple[str, int, int, str, int]]:
    """(skill, pose, index, variant, seed) of every benchmark execution."""
    items = []
    for skill in skills:
        failures = [v for v in VARIANTS[skill] if v != "expert" for _ in range(RUNS_PER_FAILURE)]
        plan = ["expert"] * len(failures) + failures
        for pose in TRIAL_POSES:
            for i, variant in enumerate(plan):
                items.append((skill, pose, i, variant,
                              derived_seed(seed, SKILL_CODES[skill], pose, SEED_OFFSET + i)))
    return items


def _start_pose(skill: str, pose: int, seed: int) -> np.ndarray:
    from keylfd.sim.scenes import make_scene
    from keylfd.sim.world import World

    world = World(make_scene(skill, pose, seed=derived_seed(seed, 1)), seed=derived_seed(seed, 2),
                  camera=False)
    try:
        return world.ee_pose()
    finally:
        world.close()


def run_benchmark_item(item: tuple[str, int, int, str, int]) -> BenchmarkRun:
    """Execute one benchmark item as a Table-3 trial (no goal model: scoring comes afterwards)."""
    quiet_worker()
    skill, pose, index, variant, seed = item
    plan = variant_plan(skill, variant, _start_pose(skill, pose, seed))
    t = run_trial(None, skill, pose, seed, plan=plan)
    return BenchmarkRun(skill, pose, index, variant, bool(t.success), t.observations, dict(t.quantities))


def roc_auc(scores: np.ndarray, labels: np.ndarray) -> float | None:
    """P(score of a success > score of a failure), ties one half (Mann-Whitney); None without both classes."""
    s, y = np.asarray(scores, dtype=np.float64), np.asarray(labels, dtype=bool)
    pos, neg = s[y], s[~y]
    if pos.size == 0 or neg.size == 0:
        return None
    greater = (pos[:, None] > neg[None, :]).sum()
    ties = (pos[:, None] == neg[None, :]).sum()
    return float((greater + 0.5 * ties) / (pos.size * neg.size))


def judge_scores(model: Any, observations: np.ndarray) -> tuple[float, float | None, bool | None]:
    """(paper log-likelihood, judge margin, judge verdict) of one execution; ``-inf`` / failed when unseen.

    The margin is :attr:`keylfd.monitoring.monitor.Verdict.margin` (>= 0: accepted), None (and the
    verdict None) for a skill without a judge.
    """
    has_judge = getattr(model, "judge", None) is not None
    if len(observations) == 0:
        return -math.inf, (-math.inf if has_judge else None), (False if has_judge else None)
    verdict = model.monitor(observations)
    if verdict.monitor != "judge":
        return float(verdict.log_likelihood), None, None
    return float(verdict.log_likelihood), float(verdict.margin), bool(verdict.success)


def score_benchmark(runs: Sequence[BenchmarkRun], models: Mapping[str, Any],
                    calibrated: Mapping[str, float] | None = None) -> dict[str, Any]:
    """The benchmark's results for one skill, ``models`` {teacher: Skill}.

    ``auc`` / ``median_auc`` and the ``calibrated`` accuracy are the goal judge's (its margin, its
    verdict); ``paper_monitor`` holds the paper's monitor's AUC (whole-sequence log-likelihood)
    and ``accuracy.paper`` its accuracy at log tau = -500.  ``calibrated`` {teacher: tau_c}, if
    given, adds the accuracy of the whole-sequence likelihood against each teacher's calibrated
    tau (``accuracy.sequence_calibrated``, for comparison with turn 2).
    """
    labels = np.array([r.success for r in runs], dtype=bool)
    per_teacher: dict[str, Any] = {}
    rules = ("paper", "calibrated") + (("sequence_calibrated",) if calibrated is not None else ())
    correct = dict.fromkeys(rules, 0)
    judged = 0
    lls: dict[str, list[float | None]] = {}
    margins: dict[str, list[float | None]] = {}
    n_obs = np.array([max(len(r.observations), 1) for r in runs])
    for teacher in sorted(models):
        scored = [judge_scores(models[teacher], r.observations) for r in runs]
        ll = np.array([x[0] for x in scored])
        lls[teacher] = [json_float(v) for v in ll]
        margins[teacher] = [None if x[1] is None else json_float(x[1]) for x in scored]
        verdicts = {"paper": ll >= GOAL_THRESHOLD,
                    "calibrated": np.array([bool(x[2]) for x in scored], dtype=bool)}
        taus: dict[str, Any] = {"paper": GOAL_THRESHOLD, "calibrated": "judge"}
        if calibrated is not None:
            taus["sequence_calibrated"] = float(calibrated.get(teacher, GOAL_THRESHOLD))
            verdicts["sequence_calibrated"] = ll >= taus["sequence_calibrated"]
        acc = {}
        for rule in rules:
            hits = int((verdicts[rule] == labels).sum())
            correct[rule] += hits
            acc[rule] = hits / len(runs) if len(runs) else None
        judged += len(runs)
        margin = np.array([-math.inf if x[1] is None else x[1] for x in scored])
        judge = getattr(models[teacher], "judge", None)
        # Diagnostic only (not the paper's score): log P(Q) sums one negative term per keyframe, so an
        # execution with fewer observation keyframes scores higher for that reason alone.
        per_teacher[teacher] = {"auc": roc_auc(margin, labels) if judge is not None else None,
                                "accuracy": acc, "thresholds": taus,
                                "paper_monitor": {"auc": roc_auc(ll, labels),
                                                  "auc_per_keyframe": roc_auc(ll / n_obs, labels)}}
    aucs = [v["auc"] for v in per_teacher.values() if v["auc"] is not None]
    paper_aucs = [v["paper_monitor"]["auc"] for v in per_teacher.values()
                  if v["paper_monitor"]["auc"] is not None]
    variants: dict[str, dict[str, int]] = {}
    for r in runs:
        v = variants.setdefault(r.variant, {"executions": 0, "successes": 0})
        v["executions"] += 1
        v["successes"] += int(r.success)
    return {
        "n_executions": len(runs), "n_success": int(labels.sum()), "n_failure": int((~labels).sum()),
        "n_unobserved": sum(1 for r in runs if len(r.observations) == 0),
        "per_variant": variants, "per_teacher": per_teacher,
        "median_auc": float(np.median(aucs)) if aucs else None,
        "paper_monitor": {"median_auc": float(np.median(paper_aucs)) if paper_aucs else None},
        "accuracy": {rule: (n / judged if judged else None) for rule, n in correct.items()},
        "executions": [{"pose": r.pose, "variant": r.variant, "success": r.success,
                        "n_observations": len(r.observations),
                        "log_likelihood": {t: lls[t][i] for t in lls},
                        "judge_margin": {t: margins[t][i] for t in margins}} for i, r in enumerate(runs)],
    }


def run_benchmark(skills: Sequence[str], seed: int, models: Mapping[tuple[str, str], Any],
                  calibrated: Mapping[tuple[str, str], float], jobs: int, progress: bool,
                  backend: Any) -> tuple[dict[str, Any], list[BenchmarkRun]]:
    """Execute the benchmark over ``backend`` and score it; ``models``, ``calibrated`` keyed (teacher, skill).

    Returns ({skill: results}, the executions).
    """
    items = benchmark_items(skills, seed)
    runs = map_tasks(run_benchmark_item, items, jobs, "monitoring benchmark (executions)", progress, backend)
    out = {}
    for skill in skills:
        mine = [r for r in runs if r.skill == skill]
        teachers = {t: m for (t, s), m in models.items() if s == skill and m is not None}
        taus = {t: v for (t, s), v in calibrated.items() if s == skill}
        out[skill] = score_benchmark(mine, teachers, taus)
    return out, runs

