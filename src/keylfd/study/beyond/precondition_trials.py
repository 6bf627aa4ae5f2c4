"""Pre-condition trials (issue #7): does the learned check tell executable scenes from ones that are not?

Per teacher and skill: learn the teacher's skill (:func:`~keylfd.study.trials.trial.learn_skill`), fit the
:class:`~keylfd.monitoring.precondition.PreconditionCheck` on the same demonstrations' start keyframes, then
build fresh scenes and read ONE camera frame each, with the arm in its start pose (no motion):

* valid: the normal scene at object poses 1, 2, 3;
* invalid, "done": the scene already in its goal state at poses 1, 2, 3 (close_box ``closed=True``,
  pour ``filled=True``: the scene's own physics predicate says success there -- recorded as
  ``goal_holds``);
* invalid, "absent": a bare table (``make_scene("empty")``): the object of attention is not there.
  Perception then finds nothing (ObjectNotFound), which counts as "not executable".

Six rules are scored side by side on the same observations (:mod:`keylfd.monitoring.precondition`):

* ``start``: start score >= its held-out threshold, all 43 features (the check as first specified);
* ``start_vs_goal``: also the start-minus-goal log ratio >= the threshold separating held-out first
  keyframes from held-out last ones;
* ``box_start`` / ``box_start_vs_goal``: the same on the marginal of the object's colour and box
  geometry only (``BOX_FEATURES``: mean colour, volume, surface area, sides, aspect ratio, area per
  volume), leaving out what depends on what else is in view (point count, volume per point, the
  surface histogram) and the pose-relative features (0 in every first keyframe);
* ``judge_start`` / ``judge_start_vs_goal`` (issue 20: the goal judge where the goal model judges):
  the same two criteria on the features the skill's goal judge watches
  (:mod:`keylfd.monitoring.judge`, chosen from the demonstrations alone), scored against the judge's
  own HMM -- its start states (pi) and the states its demonstrations end in (zeta) -- with the
  thresholds from held-out fits on the demonstrations restricted to those features.

Seeds: scene k (0..6 in the order above) uses ``derived_seed(seed, teacher_index, code, 700 + k)``;
the skill 790, the check's cross-validation 791 (same block, no collision with trials' 99 / 100+).
The report's section is :mod:`keylfd.study.report.precondition`.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from keylfd.data.demonstration import DemoSet
from keylfd.errors import KeylfdError, ObjectNotFound
from keylfd.perception.features import CENTROID, FEATURE_NAMES, YAW
from keylfd.monitoring.precondition import PreconditionCheck
from keylfd.sim.expert import prepare_hand
from keylfd.sim.scenes import make_scene
from keylfd.sim.world import World
from keylfd.study.trials.trial import learn_skill
from keylfd.study.seeds import SKILL_CODES, derived_seed
from keylfd.study.collect.tracking import TrackingPerceiver

#: The option of each skill's scene that starts it in its goal state.
DONE_OPTION = {"close_box": "closed", "pour": "filled"}
#: Goal-vector features relative to the first keyframe (0 in any first keyframe).
RELATIVE = (*range(CENTROID.start, CENTROID.stop), YAW)
#: Colour and box geometry: mean_r, mean_g, mean_b, volume, surface_area, side_x, side_y, side_z,
#: aspect_ratio, area_per_volume.
BOX_FEATURES = tuple(FEATURE_NAMES.index(n) for n in (
    "mean_r", "mean_g", "mean_b", "volume", "surface_area", "side_x", "side_y", "side_z", "aspect_ratio",
    "area_per_volume"))
#: The ridge of the pre-condition's models.  Not the data-chosen one of the goal models
#: (keylfd.ridge): that ridge maximises the held-out likelihood of whole demonstrations and makes
#: the models so wide that start and goal states overlap (a closed box was accepted as a start,
#: measured); the check was designed and measured with this one.
PRECONDITION_RIDGE = 1e-3
#: The compared rules: PreconditionCheck.fit options.
RULES: dict[str, dict] = {
    "start": {},
    "start_vs_goal": {"versus_goal": True, "relative": RELATIVE},
    "box_start": {"features": BOX_FEATURES},
    "box_start_vs_goal": {"versus_goal": True, "relative": RELATIVE, "features": BOX_FEATURES},
}
#: The rules on the goal judge's chosen features (fitted per teacher: the features are the judge's).
JUDGE_RULES: dict[str, dict] = {"judge_start": {}, "judge_start_vs_goal": {"versus_goal": True}}
#: Every rule reported.
ALL_RULES = (*RULES, *JUDGE_RULES)
#: The rule to quote first: best on the development data (see benchmarks/precondition.py).
PRIMARY_RULE = "box_start_vs_goal"
POSES = (1, 2, 3)


def scene_plan(skill: str) -> list[tuple[str, int, bool]]:
    """The scenes of one (teacher, skill): (kind, pose, valid) with kind in {"normal", "done", "absent"}."""
    return [("normal", p, True) for p in POSES] + [("done", p, False) for p in POSES] + [("absent", 1, False)]


def _json(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def observe_scene(skill: str, kind: str, pose: int, seed: int) -> tuple[np.ndarray | None, bool, str]:
    """One camera frame of a fresh scene with the arm in its start pose.

    Returns (goal keyframe (43,) or None when the object is not found, physics predicate now, note).
    """
    if kind == "absent":
        scene = make_scene("empty")
    else:
        done = {DONE_OPTION[skill]: True} if kind == "done" else {}
        scene = make_scene(skill, pose, seed=derived_seed(seed, 1), **done)
    world = World(scene, seed=derived_seed(seed, 2))
    try:
        prepare_hand(world)
        goal_holds = bool(world.outcome().success)
        perceiver = TrackingPerceiver()
        perceiver.expect_placement(skill, pose)
        try:
            return np.asarray(perceiver(world.capture().cloud).features, dtype=np.float64), goal_holds, ""
        except ObjectNotFound as err:
            return None, goal_holds, f"object not found: {err}"
    finally:
        world.close()


def precondition_trials(teacher: str, teacher_index: int, skill: str, demos: DemoSet, seed: int,
                        restarts: int = 10) -> dict:
    """Learn ``teacher``'s ``skill`` and its pre-condition checks; judge the valid and invalid scenes.

    Returns a JSON-ready dict: ``teacher``, ``skill``, ``checks`` ({rule: the learned rule}),
    ``error`` (None, or why nothing could be learned: every scene is then recorded as rejected),
    ``scenes`` (one dict per scene: kind, pose, valid, goal_holds (physics predicate), found,
    note, and per rule {accepted, score, ratio, threshold, ratio_threshold}).
    """
    code = SKILL_CODES[skill]
    out: dict = {"teacher": teacher, "skill": skill, "checks": {}, "error": None, "scenes": []}
    models: dict[str, tuple[Any, Callable[[np.ndarray], np.ndarray]]] = {}
    checks: dict[str, PreconditionCheck] = {}
    try:
        learned = learn_skill(demos, restarts, derived_seed(seed, teacher_index, code, 790),
                              goal_ridge=PRECONDITION_RIDGE)
        for rule, options in RULES.items():
            checks[rule] = PreconditionCheck.fit(demos, restarts=restarts, reg_covar=PRECONDITION_RIDGE,
                                                 random_state=derived_seed(seed, teacher_index, code, 791),
                                                 **options)
            models[rule] = (learned.goal_model, lambda q: q)
        judge = learned.judge
        if judge is not None:
            chosen = list(judge.features.indices)
            seqs = [judge.features.take(np.asarray(g)) for g in demos.goal_sequences(include_goal_only=True)]
            relative = [i for i, f in enumerate(chosen) if f in RELATIVE]
            fold_seed = derived_seed(seed, teacher_index, code, 791)
            for rule, options in JUDGE_RULES.items():
                checks[rule] = PreconditionCheck.fit(seqs, restarts=restarts, reg_covar=PRECONDITION_RIDGE,
                                                     random_state=fold_seed, relative=relative, **options)
                # One observation (D,) in, its chosen features (d,) out.
                models[rule] = (judge.model, lambda q, take=judge.features.take: take(np.atleast_2d(q))[0])
            out["judge_features"] = judge.features.names(FEATURE_NAMES)
        out["checks"] = {rule: c.as_dict() for rule, c in checks.items()}
    except KeylfdError as err:
        out["error"] = f"learning failed: {err}"
        checks = {}
    for k, (kind, pose, valid) in enumerate(scene_plan(skill)):
        q, goal_holds, note = observe_scene(skill, kind, pose,
                                            derived_seed(seed, teacher_index, code, 700 + k))
        rec = {"kind": kind, "pose": pose, "valid": valid, "goal_holds": goal_holds, "found": q is not None,
               "note": note, "rules": {}}
        for rule in ALL_RULES:
            r = {"accepted": False, "score": None, "ratio": None, "threshold": None, "ratio_threshold": None}
            if q is not None and rule in checks:
                c = checks[rule]
                model, view = models[rule]
                ok, score, threshold = c.check(model, view(q))
                r.update(accepted=ok, score=_json(score), ratio=_json(c.ratio(model, view(q))),
                         threshold=threshold, ratio_threshold=c.ratio_threshold)
            rec["rules"][rule] = r
        out["scenes"].append(rec)
    return out


def _accuracy(scenes: list[dict], rule: str) -> dict:
    right = sum(int(s["rules"][rule]["accepted"] == s["valid"]) for s in scenes)
    return {"correct": right, "n": len(scenes), "accuracy": right / len(scenes) if scenes else None}


def precondition_stats(records: list[dict]) -> dict:
    """Per skill and rule: accuracy on valid and invalid scenes (and per kind), overall, per teacher."""
    out: dict = {"rules": list(ALL_RULES), "primary": PRIMARY_RULE, "skills": {}}
    for skill in sorted({r["skill"] for r in records}):
        recs = [r for r in records if r["skill"] == skill]
        allsc = [s for r in recs for s in r["scenes"]]
        per_rule = {}
        for rule in ALL_RULES:
            per_rule[rule] = {
                "valid": _accuracy([s for s in allsc if s["valid"]], rule),
                "invalid": _accuracy([s for s in allsc if not s["valid"]], rule),
                "done": _accuracy([s for s in allsc if s["kind"] == "done"], rule),
                "absent": _accuracy([s for s in allsc if s["kind"] == "absent"], rule),
                "overall": _accuracy(allsc, rule),
                "per_teacher": {r["teacher"]: _accuracy(r["scenes"], rule) for r in recs},
            }
        out["skills"][skill] = {"n_teachers": len(recs), "rules": per_rule,
                                "errors": {r["teacher"]: r["error"] for r in recs if r["error"]},
                                "goal_holds_in_done": all(s["goal_holds"] for s in allsc
                                                          if s["kind"] == "done")}
    return out
