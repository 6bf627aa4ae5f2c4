"""How a skill is learned: the settings every later fit on the same demonstrations repeats.

A :class:`keylfd.skill.Skill` keeps its :class:`LearnConfig`.  Whatever is fitted afterwards
from the demonstrations it was learned from -- early stop's progress thresholds, the
pre-condition check, a self-improved action model -- must select its models the same way
(same goal keyframes, restarts, covariance, seed, ridge), or its held-out scores describe
another model than the one that monitors.  This is the one place those settings are read from;
``Skill.info`` is provenance for people (counts, teachers, the ridge's evidence), not settings.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from keylfd.errors import DataError, FormatError, InvalidChoiceError
from keylfd.hmm import COVARIANCES
from keylfd.monitoring.judge import GoalJudge, JudgeRule
from keylfd.ranges import check_int
from keylfd.ridge import RidgeSearch, check_ridge

if TYPE_CHECKING:
    import numpy as np

    from keylfd.data.demonstration import DemoSet

#: Which demonstrations' goal keyframes the goal model learns from: all of them, or the
#: kinesthetic ones only (the paper's "Reduced").
GOAL_FROM = ("all", "kinesthetic")
#: GaussianHMM hyperparameters ``hmm_kwargs`` may set (the others are chosen by the selection).
HMM_KWARGS = ("reg_covar", "n_iter", "tol", "pseudocount")


@dataclass(frozen=True)
class LearnConfig:
    """The learning settings of a skill (:meth:`keylfd.skill.Skill.learn`).

    Attributes
    ----------
    goal_from : {"all", "kinesthetic"}
        Goal keyframes of all demonstrations, or of the kinesthetic ones only.
    restarts : int
        Baum-Welch runs per number of states in the BIC selection (>= 1).
    random_state : int or None
        Seed of both selections (None: fresh entropy, not reproducible).
    covariance : {"full", "diag"}
    goal_ridge : float or "auto"
        The goal model's ``reg_covar``; ``"auto"`` chooses it by held-out likelihood.
    ridge_search : RidgeSearch
        How ``"auto"`` searches.
    hmm_kwargs : dict
        Further GaussianHMM hyperparameters of both models; ``reg_covar`` here is the action
        model's ridge only.
    judge : JudgeRule
        How the goal judge is learned (:mod:`keylfd.monitoring.judge`).
    """

    goal_from: str = "all"
    restarts: int = 10
    random_state: int | None = None
    covariance: str = "full"
    goal_ridge: float | str = "auto"
    ridge_search: RidgeSearch = RidgeSearch()
    hmm_kwargs: Mapping[str, Any] = field(default_factory=dict)
    judge: JudgeRule = JudgeRule()

    def __post_init__(self) -> None:
        if self.goal_from not in GOAL_FROM:
            raise InvalidChoiceError("goal_from", self.goal_from, GOAL_FROM)
        if self.covariance not in COVARIANCES:
            raise InvalidChoiceError("covariance", self.covariance, COVARIANCES)
        check_int(self.restarts, "restarts", 1)
        if self.random_state is not None:
            check_int(self.random_state, "random_state", 0)
        object.__setattr__(self, "goal_ridge", check_ridge(self.goal_ridge))
        if not isinstance(self.ridge_search, RidgeSearch):
            raise DataError(f"ridge_search: expected a RidgeSearch, got {type(self.ridge_search).__name__}")
        unknown = sorted(set(self.hmm_kwargs) - set(HMM_KWARGS))
        if unknown:
            raise InvalidChoiceError("hmm_kwargs", unknown[0], HMM_KWARGS)
        object.__setattr__(self, "hmm_kwargs", dict(self.hmm_kwargs))
        if not isinstance(self.judge, JudgeRule):
            raise DataError(f"judge: expected a JudgeRule, got {type(self.judge).__name__}")

    def fit_judge(self, goals: list[np.ndarray], random_state: int) -> GoalJudge | None:
        """The goal judge of goal keyframe sequences ``goals``, or None with fewer than 3 of them.

        Its HMM is selected with this config's restarts and covariance and the judge rule's own
        ridge (:mod:`keylfd.monitoring.judge`).
        """
        if len(goals) < 3:
            return None
        return GoalJudge.fit(goals, self.restarts, random_state, self.covariance, self.judge,
                             **self.goal_kwargs)

    def goal_sequences(self, demoset: DemoSet) -> list[np.ndarray]:
        """The goal keyframe sequences of ``demoset`` the goal model learns from (``goal_from``)."""
        return demoset.goal_sequences(include_goal_only=self.goal_from == "all")

    def refit_kwargs(self, goal_reg_covar: float) -> dict[str, Any]:
        """Settings of a later held-out fit of the goal model (progress thresholds, pre-condition).

        The config's restarts and covariance, its seed (0 when learning had none) and the goal
        model's own ridge ``goal_reg_covar``.
        """
        seed = 0 if self.random_state is None else self.random_state
        return {"restarts": self.restarts, "random_state": seed, "covariance": self.covariance,
                "reg_covar": float(goal_reg_covar)}

    @property
    def goal_kwargs(self) -> dict[str, Any]:
        """``hmm_kwargs`` of the goal model (its ridge is ``goal_ridge``, not ``reg_covar``)."""
        return {k: v for k, v in self.hmm_kwargs.items() if k != "reg_covar"}

    def as_dict(self) -> dict[str, Any]:
        """JSON-ready form (what :meth:`keylfd.skill.Skill.save` writes)."""
        return {"goal_from": self.goal_from, "restarts": int(self.restarts),
                "random_state": None if self.random_state is None else int(self.random_state),
                "covariance": self.covariance, "goal_ridge": self.goal_ridge,
                "ridge_search": self.ridge_search.as_dict(), "hmm_kwargs": dict(self.hmm_kwargs),
                "judge": self.judge.as_dict()}

    @classmethod
    def from_dict(cls, d: Mapping[str, Any], where: str = "config") -> LearnConfig:
        """Inverse of :meth:`as_dict`; a FormatError naming ``where`` and the field if it is invalid."""
        if not isinstance(d, Mapping):
            raise FormatError(f"{where}: expected an object, got {type(d).__name__}")
        try:
            return cls(goal_from=d.get("goal_from", "all"), restarts=d.get("restarts", 10),
                       random_state=d.get("random_state"), covariance=d.get("covariance", "full"),
                       goal_ridge=d.get("goal_ridge", "auto"),
                       ridge_search=RidgeSearch.from_dict(d.get("ridge_search", {})),
                       hmm_kwargs=dict(d.get("hmm_kwargs", {})),
                       judge=JudgeRule.from_dict(d.get("judge", {})))
        except (DataError, TypeError, ValueError) as err:
            raise FormatError(f"{where}: {err}") from None

    @classmethod
    def from_info(cls, info: Mapping[str, Any], goal_reg_covar: float) -> LearnConfig:
        """The settings of a skill saved before skills kept their config, read from its ``info``.

        Such files recorded goal_from, restarts, covariance, random_state and (since the ridge
        choice) ``goal_ridge.setting`` and its ``search`` in ``info``; older ones used a fixed goal
        ridge, the goal model's own ``reg_covar``.
        """
        ridge = info.get("goal_ridge")
        ridge = ridge if isinstance(ridge, Mapping) else {}
        return cls.from_dict({"goal_from": info.get("goal_from", "all"), "restarts": info.get("restarts", 10),
                              "random_state": info.get("random_state"),
                              "covariance": info.get("covariance", "full"),
                              "goal_ridge": ridge.get("setting", float(goal_reg_covar)),
                              "ridge_search": ridge.get("search", {})}, where="info")
