"""A learned skill: an action model and a goal model from the same demonstrations (paper Sec. 3).

The two are separate HMMs with their own number of states: the action model
over the kinesthetic demonstrations' end-effector poses in the object frame
(7-D), the goal model over the goal keyframes (43-D perceptual features) of
all demonstrations (``goal_from="all"``) or of the kinesthetic ones only
(``"kinesthetic"``, the paper's "Reduced").

A skill keeps how it was learned (:class:`keylfd.config.LearnConfig`), so that what is fitted
later on the same demonstrations repeats it: early stop's progress thresholds
(:meth:`Skill.fit_progress`) and the pre-condition check (:meth:`Skill.fit_precondition`), which
a saved skill then carries too.

File format (``Skill.save``): one ``.npz`` (``allow_pickle=False``) with a JSON
manifest (format ``"keylfd.skill"``, version, both models' hyperparameters,
BIC tables, thresholds, the learning config, progress thresholds and pre-condition
check when fitted, provenance, SHA-256 of the arrays) and the models' arrays prefixed
``action__`` / ``goal__``.  Written atomically; a file of another version, edited or
truncated, is rejected with a FormatError.  Files written before skills kept their config
(or their progress thresholds) still load: the config is read from their ``info``.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from keylfd import __version__
from keylfd.config import GOAL_FROM, LearnConfig
from keylfd.data.container import read_container, write_container
from keylfd.data.demonstration import DemoSet
from keylfd.errors import DataError, FormatError
from keylfd.execution import action, poses
from keylfd.execution import planning as planners
from keylfd.execution.trajectory import Trajectory
from keylfd.hmm import BicRow, GaussianHMM, select_bic
from keylfd.monitoring.judge import GoalJudge
from keylfd.monitoring.monitor import (ACTION_THRESHOLD, GOAL_THRESHOLD, ProgressThreshold, Verdict,
                                       check_monitor, monitor)
from keylfd.monitoring.precondition import PreconditionCheck
from keylfd.monitoring.progress import fit_progress_threshold
from keylfd.ridge import RidgeSearch, resolve_ridge

SKILL_FORMAT = "keylfd.skill"
SKILL_VERSION = 1
__all__ = ["GOAL_FROM", "SKILL_FORMAT", "SKILL_VERSION", "Skill", "prepare_actions"]


def prepare_actions(sequences: list[np.ndarray]) -> list[np.ndarray]:
    """Action keyframes with every quaternion on one common hemisphere (q and -q are one rotation)."""
    lengths = [len(s) for s in sequences]
    stacked = np.concatenate(sequences)
    stacked[:, 3:] = poses.common_hemisphere(stacked[:, 3:])
    return np.split(stacked, np.cumsum(lengths)[:-1])


@dataclass(frozen=True, eq=False)
class Skill:
    """An action model (how) and a goal model (what) learned from one demonstration set.

    Attributes
    ----------
    action_model, goal_model : GaussianHMM
    action_bic, goal_bic : tuple of BicRow
        The model-selection tables.
    goal_threshold, action_threshold : float
        log tau for monitoring (defaults: the paper's -500 and -1000).
    info : dict
        Provenance for people: skill name, teachers, numbers of demonstrations, the settings as
        learned, the action model's structure, the goal ridge's evidence.
    config : LearnConfig
        How both models were learned; what later fits on the same demonstrations repeat.
    progress : ProgressThreshold or None
        Early stop's progress-dependent thresholds (:meth:`fit_progress`).
    precondition : PreconditionCheck or None
        Whether a scene is one the skill starts from (:meth:`fit_precondition`).
    judge : GoalJudge or None
        The goal judge (:mod:`keylfd.monitoring.judge`), fitted by :meth:`learn` from 3 goal
        demonstrations on; :meth:`monitor` uses it unless asked for the paper's monitor.
    """

    action_model: GaussianHMM
    goal_model: GaussianHMM
    action_bic: tuple[BicRow, ...] = ()
    goal_bic: tuple[BicRow, ...] = ()
    goal_threshold: float = GOAL_THRESHOLD
    action_threshold: float = ACTION_THRESHOLD
    info: dict[str, Any] = field(default_factory=dict)
    config: LearnConfig = LearnConfig()
    progress: ProgressThreshold | None = None
    precondition: PreconditionCheck | None = None
    judge: GoalJudge | None = None

    @classmethod
    def learn(cls, demoset: DemoSet, goal_from: str = "all", restarts: int = 10,
              random_state: int | None = None, covariance: str = "full", progress: bool = False,
              goal_threshold: float = GOAL_THRESHOLD, action_threshold: float = ACTION_THRESHOLD,
              goal_ridge: float | str = "auto", ridge_search: RidgeSearch = RidgeSearch(),
              **hmm_kwargs: Any) -> Skill:
        """Learn both models with BIC model selection (``restarts`` Baum-Welch runs per N).

        Needs at least 2 kinesthetic demonstrations (action model) and at least 2
        goal demonstrations (goal model).  ``goal_ridge`` is the goal model's ``reg_covar``:
        ``"auto"`` chooses it from the goal demonstrations by held-out likelihood
        (:func:`keylfd.ridge.choose_ridge` with ``ridge_search``; recorded in
        ``info["goal_ridge"]``), a number fixes it.  ``reg_covar`` in ``hmm_kwargs`` is the
        action model's ridge only.
        """
        if not isinstance(demoset, DemoSet):
            raise DataError(f"Skill.learn: expected a DemoSet, got {type(demoset).__name__}")
        config = LearnConfig(goal_from, restarts, random_state, covariance, goal_ridge, ridge_search,
                             hmm_kwargs)
        actions = demoset.action_sequences()
        goals = config.goal_sequences(demoset)
        if len(actions) < 2:
            raise DataError("Skill.learn: the action model needs at least 2 kinesthetic demonstrations, "
                            f"got {len(actions)}")
        if len(goals) < 2:
            raise DataError("Skill.learn: the goal model needs at least 2 goal demonstrations, "
                            f"got {len(goals)}")
        seeds = np.random.SeedSequence(random_state).generate_state(3)  # action, goal, judge
        prepared = prepare_actions(actions)
        action_model, action_bic = select_bic(prepared, restarts=restarts, covariance=covariance,
                                              random_state=int(seeds[0]), progress=progress, **hmm_kwargs)
        goal_kwargs = config.goal_kwargs
        choice = resolve_ridge(goal_ridge, goals, ridge_search, covariance, **goal_kwargs)
        goal_model, goal_bic = select_bic(goals, restarts=restarts, covariance=covariance,
                                          random_state=int(seeds[1]), progress=progress,
                                          reg_covar=choice.ridge, **goal_kwargs)
        judge = config.fit_judge(goals, int(seeds[2]))
        search = {"search": ridge_search.as_dict()} if goal_ridge == "auto" else {}
        info = {
            "skills": demoset.skills, "teachers": demoset.teachers,
            "n_action_demonstrations": len(actions), "n_goal_demonstrations": len(goals),
            "goal_from": goal_from, "restarts": restarts, "covariance": covariance,
            "random_state": random_state, "keylfd_version": __version__,
            **planners.action_structure(action_model, prepared),
            "goal_ridge": {"setting": config.goal_ridge, **choice.as_dict(), **search},
        }
        return cls(action_model, goal_model, tuple(action_bic), tuple(goal_bic),
                   float(goal_threshold), float(action_threshold), info, config, judge=judge)

    def goal_sequences(self, demoset: DemoSet) -> list[np.ndarray]:
        """The goal keyframe sequences of ``demoset`` this skill's goal model learns from (``goal_from``)."""
        return self.config.goal_sequences(demoset)

    def fit_progress(self, demoset: DemoSet, **rule: Any) -> Skill:
        """A copy with early stop's progress thresholds, from held-out running scores of ``demoset``.

        ``demoset`` is the one the skill was learned from; the held-out fits repeat the skill's
        config (restarts, covariance, seed) and the goal model's ridge
        (:func:`keylfd.monitoring.progress.fit_progress_threshold`; ``rule``: its margins, folds).
        """
        progress = fit_progress_threshold(self.goal_sequences(demoset),
                                          **self.config.refit_kwargs(self.goal_model.reg_covar), **rule)
        return dataclasses.replace(self, progress=progress)

    def fit_precondition(self, demoset: DemoSet, **options: Any) -> Skill:
        """A copy with a pre-condition check learned from ``demoset``'s start keyframes.

        :meth:`keylfd.monitoring.precondition.PreconditionCheck.fit` with the skill's restarts,
        covariance, seed and goal ridge; ``options`` are the check's own (``versus_goal``,
        ``features``, margins, ...).
        """
        kw = {**self.config.refit_kwargs(self.goal_model.reg_covar), **options}
        return dataclasses.replace(self, precondition=PreconditionCheck.fit(demoset, **kw))

    def plan(self, object_pose: np.ndarray | None = None, v_avg: float = 0.1, dt: float = 0.01,
             angular_speed: float = 0.5, start_pose: np.ndarray | None = None,
             path: action.StatePath | None = None, planner: str = planners.DEFAULT_PLANNER) -> Trajectory:
        """A trajectory through the state path of ``planner`` (:mod:`keylfd.execution.planning`).

        Parameters
        ----------
        object_pose : array, shape (7,), optional
            Object pose in the robot frame (from perception); without it the
            trajectory is in the object frame.
        start_pose : array, shape (7,), optional
            Current end-effector pose in the object frame: only paths from the
            nearest prior state are considered.
        path : StatePath, optional
            A path to execute instead of the planner's (e.g. Alg. 1's next best).
        planner : {"alg1", "viterbi", "coverage", "medoid", "split", "demo", "demo_means"}
            ``"alg1"`` is the paper's Algorithm 1; the planner also decides the keyframes along the
            path (:func:`keylfd.execution.planning.plan_keyframes`: the means, or demonstrated ones).
        """
        chosen = path if path is not None else self.state_path(start_pose, planner)
        return planners.plan_trajectory(self.action_model, self.info, chosen, planner, object_pose,
                                        v_avg=v_avg, dt=dt, angular_speed=angular_speed)

    def state_path(self, start_pose: np.ndarray | None = None,
                   planner: str = planners.DEFAULT_PLANNER) -> action.StatePath:
        """The state path ``planner`` chooses (from the prior state nearest ``start_pose`` if given)."""
        planners.check_planner(planner)
        start = None if start_pose is None else action.nearest_prior_state(self.action_model, start_pose)
        return planners.plan_path(self.action_model, self.info, planner, start)

    def monitor(self, observations: np.ndarray, threshold: float | None = None,
                monitor_: str | None = None) -> Verdict:
        """The verdict on observation keyframes, shape (p, D).

        ``monitor_`` "judge" (the default when the skill has a judge) or "paper" (the paper's
        whole-sequence likelihood against ``threshold``, default ``goal_threshold``; the default
        of a skill without a judge).  Either way the verdict carries the paper's log-likelihood.
        """
        chosen = check_monitor(monitor_ or ("judge" if self.judge is not None else "paper"))
        if chosen == "judge" and self.judge is None:
            raise DataError("monitor: this skill has no goal judge (learned from fewer than 3 goal "
                            "demonstrations, or saved before judges); use monitor 'paper'")
        return monitor(self.goal_model, observations, self.goal_threshold if threshold is None else threshold,
                       self.judge if chosen == "judge" else None)

    def recognize_actions(self, actions: np.ndarray, threshold: float | None = None) -> Verdict:
        """The action model's verdict on a sequence of action keyframes, shape (p, 7), object frame."""
        a = poses.check_pose(np.atleast_2d(actions), "actions")
        a[:, 3:] = poses.align_to_reference(a[:, 3:], self._action_hemisphere())
        return monitor(self.action_model, a, self.action_threshold if threshold is None else threshold)

    def _action_hemisphere(self) -> np.ndarray:
        q = np.asarray(self.action_model.means_)[:, 3:]
        return poses.common_hemisphere(q).mean(axis=0)

    def with_thresholds(self, goal: float | None = None, action_: float | None = None) -> Skill:
        """A copy with other monitoring thresholds."""
        goal_threshold = self.goal_threshold if goal is None else float(goal)
        action_threshold = self.action_threshold if action_ is None else float(action_)
        return dataclasses.replace(self, goal_threshold=goal_threshold, action_threshold=action_threshold)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the skill to ``path`` atomically (see the module docstring)."""
        arrays = {}
        for prefix, model in (("action", self.action_model), ("goal", self.goal_model)):
            arrays.update({f"{prefix}__{k}": np.asarray(v) for k, v in model.get_params_arrays().items()})
        if self.judge is not None:
            arrays.update({f"judge__{k}": v for k, v in self.judge.arrays().items()})
        manifest = {
            "info": self.info, "config": self.config.as_dict(),
            "goal_threshold": self.goal_threshold, "action_threshold": self.action_threshold,
            "action_hyperparams": self.action_model.get_hyperparams(),
            "goal_hyperparams": self.goal_model.get_hyperparams(),
            "action_bic": [dataclasses.asdict(r) for r in self.action_bic],
            "goal_bic": [dataclasses.asdict(r) for r in self.goal_bic],
            "progress": None if self.progress is None else self.progress.as_dict(),
            "precondition": None if self.precondition is None else self.precondition.as_dict(),
            "judge": None if self.judge is None else self.judge.as_dict(),
        }
        return write_container(path, SKILL_FORMAT, SKILL_VERSION, manifest, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> Skill:
        """Read a skill written by :meth:`save`."""
        manifest, arrays = read_container(path, SKILL_FORMAT, SKILL_VERSION)
        models = {}
        bic = {}
        for prefix in ("action", "goal"):
            sub = {k.split("__", 1)[1]: v for k, v in arrays.items() if k.startswith(prefix + "__")}
            hyper = manifest.get(f"{prefix}_hyperparams")
            if not sub or not isinstance(hyper, dict):
                raise FormatError(f"{path}: the {prefix} model is missing")
            try:
                models[prefix] = GaussianHMM.from_arrays(hyper, sub)
                bic[prefix] = tuple(BicRow(**row) for row in manifest.get(f"{prefix}_bic", []))
            except (DataError, TypeError, KeyError) as err:
                raise FormatError(f"{path}: {prefix} model: {err}") from None
        try:
            info = dict(manifest.get("info", {}))
            goal_threshold = float(manifest["goal_threshold"])
            action_threshold = float(manifest["action_threshold"])
        except (KeyError, TypeError, ValueError) as err:
            raise FormatError(f"{path}: field {err} missing or invalid") from None
        if "config" in manifest:
            config = LearnConfig.from_dict(manifest["config"], where=f"{path}: config")
        else:  # written before skills kept their config
            config = LearnConfig.from_info(info, models["goal"].reg_covar)
        progress = manifest.get("progress")
        precondition = manifest.get("precondition")
        judge = manifest.get("judge")
        if judge is not None:
            judge = GoalJudge.from_saved(judge, {k.split("__", 1)[1]: v for k, v in arrays.items()
                                                 if k.startswith("judge__")}, f"{path}: judge")
        return cls(models["action"], models["goal"], bic["action"], bic["goal"], goal_threshold,
                   action_threshold, info, config,
                   None if progress is None else ProgressThreshold.from_dict(progress, f"{path}: progress"),
                   None if precondition is None else PreconditionCheck.from_dict(precondition,
                                                                                 f"{path}: precondition"),
                   judge)
