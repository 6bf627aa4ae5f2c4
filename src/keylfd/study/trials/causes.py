"""Why a robot execution failed: a short fixed set of causes, from physics and the plan (issue 12 item 2).

Computed after the fact, for the report, from what a trial recorded in its
``quantities`` (the learner never reads them).  Causes
(:data:`keylfd.study.trials.monitoring.CAUSES`, counted by
:func:`~keylfd.study.trials.monitoring.cause_table`), in order of
precedence -- the first that applies is ``failure_cause``, all that apply are
``failure_causes``.  The order follows the pipeline (perception -> planning ->
execution -> physics): a cause upstream explains the symptoms downstream (a
box perceived 90 degrees off is then also pushed, a plan without the tilt then
leaves the beans in the cup).

``object not observed``
    Perception found no object before the arm moved: nothing was planned.
``no plan``
    The planner found no state path (nothing moved).
``unreachable (IK)``
    Some pose of the planned trajectory has no inverse-kinematics solution: the arm did not move.
``object pose misperceived``
    Perceived minus true object pose beyond :data:`POSITION_TOLERANCE` (xy) or
    :data:`YAW_TOLERANCE`, after removing the skill's median offset over the
    executions assessed together (a perceived frame that differs from the
    simulator's by one constant rotation is one frame, issue 12 item 1).  The
    yaw error is taken modulo the object's physical symmetry (:data:`YAW_PERIOD`):
    the open box's hinge makes it asymmetric, the square bowl looks and pours
    the same every quarter turn.
``skipped a demonstrated state``
    The plan leaves out a state that more than half of the teacher's
    demonstrations visit (:func:`keylfd.execution.planning.common_states`).
``box pushed or tilted``
    close_box: the box moved >= 3 cm or tilted >= 5 degrees (at the end or at any moment).
``lid not closed``
    close_box: the lid ended >= 5 degrees open with the box in place.
``tilt too small``
    pour: fewer than 90 % of the beans reached the bowl and more of the rest are still in the cup than
    spilled.
``poured beside the bowl``
    pour: fewer than 90 % reached the bowl and more were spilled than stayed in the cup.
``other``
    The physics says failed and none of the above applies.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, MutableMapping
from typing import Any

import numpy as np

from keylfd.sim.scenes.close_box import CLOSED_DEG, MAX_SHIFT, MAX_TILT_DEG

#: Largest xy error (m) and yaw error (degrees) of the perceived object pose that counts as perceived right.
POSITION_TOLERANCE = 0.02
YAW_TOLERANCE = 15.0
#: Physical yaw symmetry of each skill's object (degrees): the open box has none, the bowl is square.
YAW_PERIOD = {"touch": 180.0, "close_box": 360.0, "pour": 90.0}


def _wrap(angle: np.ndarray | float, period: float) -> np.ndarray:
    return (np.asarray(angle, dtype=float) + period / 2) % period - period / 2


def pose_offsets(executions: Iterable[Mapping[str, Any]], skill: str) -> tuple[np.ndarray, float]:
    """The skill's median perception offset: xy (m), shape (2,), and yaw (degrees).

    The yaw is a circular median modulo the object's symmetry (:data:`YAW_PERIOD`).
    """
    period = YAW_PERIOD.get(skill, 360.0)
    rows = [e["quantities"] for e in executions if "pose_error_yaw_deg" in e.get("quantities", {})]
    if not rows:
        return np.zeros(2), 0.0
    xy = np.median([[q["pose_error_x_m"], q["pose_error_y_m"]] for q in rows], axis=0)
    yaws = _wrap([q["pose_error_yaw_deg"] for q in rows], period)
    # Circular median: the candidate yaw with the smallest summed wrapped distance to all others.
    cost = [np.abs(_wrap(yaws - c, period)).sum() for c in yaws]
    return xy, float(yaws[int(np.argmin(cost))])


def causes_of(skill: str, success: bool | None, q: Mapping[str, float], offset_xy: np.ndarray = np.zeros(2),
              offset_yaw: float = 0.0) -> list[str]:
    """Every cause (in precedence order) of a failed execution; [] on success or without a verdict."""
    if success is None or success:
        return []
    found: list[str] = []
    if not q.get("learned", 1.0) or not q.get("planned", 1.0):
        found.append("no plan")
    elif "pose_error_yaw_deg" not in q and q.get("n_keyframes", 0.0) == 0.0 and not q.get("executed", 0.0):
        found.append("object not observed")
    elif not q.get("executed", 0.0):
        found.append("unreachable (IK)")
    if "pose_error_yaw_deg" in q:
        dxy = np.hypot(q["pose_error_x_m"] - offset_xy[0], q["pose_error_y_m"] - offset_xy[1])
        dyaw = abs(float(_wrap(q["pose_error_yaw_deg"] - offset_yaw, YAW_PERIOD.get(skill, 360.0))))
        if dxy > POSITION_TOLERANCE or dyaw > YAW_TOLERANCE:
            found.append("object pose misperceived")
    if q.get("plan_skipped_common_states", 0.0) > 0:
        found.append("skipped a demonstrated state")
    if skill == "close_box":
        if (q.get("box_shift_m", 0.0) >= MAX_SHIFT or q.get("box_tilt_deg", 0.0) >= MAX_TILT_DEG
                or q.get("box_max_tilt_deg", 0.0) >= MAX_TILT_DEG):
            found.append("box pushed or tilted")
        elif q.get("lid_angle_deg", 0.0) >= CLOSED_DEG:
            found.append("lid not closed")
    elif skill == "pour" and "beans_in_cup" in q:
        found.append("tilt too small" if q["beans_in_cup"] >= q.get("beans_spilled", 0.0) else "poured "
                                                                                               "beside the "
                                                                                               "bowl")
    return found or ["other"]


def add_causes(executions: list[MutableMapping[str, Any]], skill: str) -> None:
    """Set ``failure_cause`` (None on success) and ``failure_causes`` on every execution dict, in place."""
    xy, yaw = pose_offsets(executions, skill)
    for e in executions:
        found = causes_of(skill, e.get("success"), e.get("quantities", {}), xy, yaw)
        e["failure_cause"] = found[0] if found else None
        e["failure_causes"] = found
