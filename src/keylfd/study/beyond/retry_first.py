"""A retry episode's first try taken from the Table-3 execution of the same scene and plan, when exact.

Try 1 of a retry episode is the Table-3 scene (same seed) with the same plan (the default
planner's path, the trajectory :meth:`keylfd.skill.Skill.plan` gives).  Online early stop only
*reads* the observations; as long as it raises no alarm the arm and the physics do exactly what
they did in the Table-3 execution, and the decision after keyframe k depends only on observations
up to k.  So when the recorded running scores of that execution raise no alarm, try 1 is that
execution and need not be run again (a third of the retry experiment's simulation); when they
do, the arm would have stopped early and try 1 is executed.
"""

from __future__ import annotations

import math

import numpy as np

from keylfd.execution.planning import retry_plans
from keylfd.monitoring.monitor import ProgressThreshold
from keylfd.skill import Skill
from keylfd.study.trials.monitoring import Execution
from keylfd.study.crossval.thresholds import json_float


def first_try(model: Skill, execution: Execution | None, seed: int, progress: ProgressThreshold | None,
              threshold: float | None, tries: int, plan_seed: int) -> dict | None:
    """The try-1 record of :func:`~keylfd.study.beyond.retry.retry_episode` from ``execution`` (None: run it).

    ``threshold`` None: the goal judge decides (the execution's ``judge`` entry: its running
    course score against ``progress``, None meaning no early stop, and its verdict); a number:
    the paper's monitor (the 43-D running scores and log-likelihood).  None when there is no
    execution, it did not run (nothing perceived or planned, unreachable), it has no judge entry
    to decide with, or its running scores raise an alarm (online, the arm would have stopped there).
    """
    if execution is None or not execution.quantities.get("executed", 0.0):
        return None
    if threshold is None and execution.judge is None:
        return None
    if threshold is None:
        running = [-math.inf if v is None else float(v) for v in execution.judge.get("running", [])]
    else:
        running = [float(v) for v in execution.running]
    if progress is not None and any(v < progress.at(k) for k, v in enumerate(running)):
        return None
    plan = next(iter(retry_plans(model, None, tries=tries, random_state=plan_seed)))
    ll = float(execution.log_likelihood)
    judged = (bool(execution.judge["success"]) if threshold is None
              else bool(math.isfinite(ll) and ll >= threshold))
    return {"try": 1, "seed": int(seed), "kind": plan.kind, "states": list(plan.path.states),
            "keyframes": np.round(plan.keyframes, 6).tolist(), "alarm_at": None,
            "running": [json_float(v) for v in running] if progress is not None else [],
            "progress": [] if progress is None else [json_float(progress.at(k)) for k in range(len(running))],
            "stopped_at": None, "log_likelihood": json_float(ll), "judged_success": judged,
            "judge": None if execution.judge is None else dict(execution.judge),
            "success": bool(execution.success),
            "n_keyframes": int(execution.quantities.get("n_keyframes", 0)),
            "quantities": {k: json_float(v) for k, v in execution.quantities.items()}, "from_table3": True}
