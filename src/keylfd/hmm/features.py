"""Which features a skill changes: a selection learned from the demonstrations alone.

The goal model sees a generic perceptual space (43 features of the object), but a
skill changes only a few of them: closing a box changes its colour seen from above
and its height, pouring changes the bowl's colour.  Everything else in the space
varies from execution to execution for reasons unrelated to the outcome (the arm
occluding the object, the camera), and in a whole-sequence likelihood it drowns the
few features that carry the outcome.  The paper names a per-skill feature selection
on top of the generic space as its next step (Sec. 8); this is one.

The rule (no failure labels, no per-skill setting): the *effect size* of feature j
between the first and the last keyframe of the demonstrations,

    d_j = |mean(last_j) - mean(first_j)| / sqrt((var(first_j) + var(last_j)) / 2)

(sample variances, ``ddof=1``), and the chosen features are those with
``d_j >= min_effect`` (2 pooled standard deviations by default: pouring changes the bowl's
colour by only about 2, because the empty bowl's colour already varies with the faces the camera
sees, and at 3 most pour teachers' judges watched a single surface bin).

``statistic="median"`` is the robust form, medians and ``1.4826 * MAD`` (the median absolute
deviation scaled to a normal's standard deviation) in place of means and standard deviations:
one or two odd demonstrations of a handful (a last keyframe with few beans in the bowl) no longer
inflate the spread of a feature the skill changes.  Measured on the study's benchmark at seeds 0
and 1 (README, "The goal judge") it helps close_box's judges a little and pour's not, so it is
an option, not the default.

If fewer than ``min_features`` pass, the ``min_features`` largest are taken; at most
``max_features`` (the largest) are kept, so that a handful of demonstrations can
still fit full covariances on them.  A feature that does not vary within first or
within last keyframes but differs between them has an infinite effect; one that
is constant throughout has none.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from keylfd.errors import DataError, FormatError, InvalidChoiceError
from keylfd.hmm._checks import check_sequences
from keylfd.ranges import check_float, check_int


@dataclass(frozen=True)
class FeatureSelection:
    """The selection rule's hyperparameters (module docstring).

    Attributes
    ----------
    min_effect : float
        Smallest effect size (pooled standard deviations) a chosen feature has (> 0).
    min_features : int
        At least this many features are chosen (>= 1).
    max_features : int
        At most this many (>= ``min_features``).
    statistic : {"mean", "median"}
        The effect size's centre and spread: mean and standard deviation (default), or median and
        scaled MAD.
    """

    min_effect: float = 2.0
    min_features: int = 1
    max_features: int = 8
    statistic: str = "mean"

    def __post_init__(self) -> None:
        check_float(self.min_effect, "min_effect", 0.0, low_open=True)
        check_int(self.min_features, "min_features", 1)
        check_int(self.max_features, "max_features", int(self.min_features))
        if self.statistic not in STATISTICS:
            raise InvalidChoiceError("feature selection statistic", self.statistic, STATISTICS)

    def select(self, sequences: Sequence[np.ndarray]) -> ChosenFeatures:
        """The features ``sequences`` (keyframe sequences, shape (T_k, D) each) change from first to last."""
        seqs = check_sequences(sequences)
        if len(seqs) < 2:
            raise DataError(f"feature selection: needs at least 2 demonstrations, got {len(seqs)}")
        effect = effect_sizes(seqs, self.statistic)
        order = sorted(range(effect.size), key=lambda j: (-effect[j], j))  # largest first, stable
        passed = [j for j in order if effect[j] >= self.min_effect]
        n = min(max(len(passed), self.min_features), self.max_features, effect.size)
        chosen = sorted(order[:n])
        return ChosenFeatures(tuple(chosen), tuple(float(effect[j]) for j in chosen), effect.size)

    def as_dict(self) -> dict[str, object]:
        centre, spread = ("median", "(1.4826 MAD)^2") if self.statistic == "median" else ("mean", "var")
        return {"min_effect": float(self.min_effect), "min_features": int(self.min_features),
                "max_features": int(self.max_features), "statistic": self.statistic,
                "rule": f"|{centre}(last) - {centre}(first)| / sqrt(({spread}(first) + {spread}(last)) / 2) "
                        ">= min_effect over the demonstrations' first and last keyframes; at least "
                        "min_features, at most max_features (the largest)"}

    @classmethod
    def from_dict(cls, d: object) -> FeatureSelection:
        """Inverse of :meth:`as_dict` (its ``rule`` text is ignored)."""
        if not isinstance(d, Mapping):
            raise DataError(f"feature selection: expected an object, got {type(d).__name__}")
        # A selection saved before "statistic" existed has no such key and gets the default it used, means.
        return cls(**{k: v for k, v in d.items() if k != "rule"})


#: The effect size's forms (:class:`FeatureSelection`'s ``statistic``).
STATISTICS: tuple[str, ...] = ("mean", "median")
#: MAD to a normal distribution's standard deviation.
MAD_TO_SD = 1.4826


def effect_sizes(sequences: Sequence[np.ndarray], statistic: str = "mean") -> np.ndarray:
    """d_j of every feature (module docstring), shape (D,); ``inf`` where only the change varies."""
    if statistic not in STATISTICS:
        raise InvalidChoiceError("feature selection statistic", statistic, STATISTICS)
    first = np.stack([np.asarray(s, dtype=np.float64)[0] for s in sequences])
    last = np.stack([np.asarray(s, dtype=np.float64)[-1] for s in sequences])
    if statistic == "median":
        def spread2(a: np.ndarray) -> np.ndarray:
            return (MAD_TO_SD * np.median(np.abs(a - np.median(a, axis=0)), axis=0)) ** 2

        diff = np.abs(np.median(last, axis=0) - np.median(first, axis=0))
        pooled = np.sqrt(0.5 * (spread2(first) + spread2(last)))
    else:
        diff = np.abs(last.mean(axis=0) - first.mean(axis=0))
        pooled = np.sqrt(0.5 * (first.var(axis=0, ddof=1) + last.var(axis=0, ddof=1)))
    # Below this the spread is rounding noise of the feature's own magnitude, not variation.
    tiny = 1e-12 * (1.0 + np.abs(np.concatenate([first, last])).max(axis=0))
    with np.errstate(divide="ignore", invalid="ignore"):
        d = np.where(pooled > tiny, diff / np.maximum(pooled, tiny), np.where(diff > tiny, np.inf, 0.0))
    return d


@dataclass(frozen=True)
class ChosenFeatures:
    """The outcome of a :class:`FeatureSelection`.

    Attributes
    ----------
    indices : tuple of int
        The chosen features, ascending indices into the D features.
    effects : tuple of float
        Their effect sizes (``inf`` allowed), in the same order.
    n_features : int
        D, the size of the space they were chosen from.
    """

    indices: tuple[int, ...]
    effects: tuple[float, ...]
    n_features: int

    def __post_init__(self) -> None:
        idx = tuple(int(i) for i in self.indices)
        if not idx or len(set(idx)) != len(idx) or list(idx) != sorted(idx) or idx[0] < 0 \
                or idx[-1] >= self.n_features or len(self.effects) != len(idx):
            raise DataError("chosen features: expected distinct ascending indices in "
                            f"0..{self.n_features - 1} "
                            f"with one effect each, got {self.indices!r} / {self.effects!r}")
        object.__setattr__(self, "indices", idx)
        object.__setattr__(self, "effects", tuple(float(e) for e in self.effects))

    def take(self, X: np.ndarray) -> np.ndarray:
        """The chosen columns of X, shape (T, D) -> (T, len(indices))."""
        x = np.asarray(X, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.n_features:
            raise DataError(f"observations: expected shape (p, {self.n_features}), got {x.shape}")
        return x[:, list(self.indices)]

    def names(self, all_names: Sequence[str] | None = None) -> list[str]:
        """The chosen features' names from ``all_names`` (D names), else ``"feature <j>"``."""
        if all_names is not None and len(all_names) == self.n_features:
            return [str(all_names[j]) for j in self.indices]
        return [f"feature {j}" for j in self.indices]

    def as_dict(self) -> dict[str, object]:
        return {"indices": list(self.indices),
                "effects": [e if np.isfinite(e) else None for e in self.effects],
                "n_features": int(self.n_features)}

    @classmethod
    def from_dict(cls, d: object, where: str = "features") -> ChosenFeatures:
        """Inverse of :meth:`as_dict`; a FormatError naming ``where`` if it is not one."""
        try:
            if not isinstance(d, Mapping):
                raise TypeError(f"expected an object, got {type(d).__name__}")
            effects = tuple(np.inf if e is None else float(e) for e in d["effects"])
            return cls(tuple(check_int(i, "index", 0) for i in d["indices"]), effects,
                       check_int(d["n_features"], "n_features", 1))
        except (KeyError, TypeError, ValueError, DataError) as err:
            raise FormatError(f"{where}: expected {{indices, effects, n_features}} ({err})") from None
