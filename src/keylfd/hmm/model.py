"""Gaussian hidden Markov model with prior π, transitions T and terminal probabilities ζ.

The model of Akgun & Thomaz, Sec. 4.5–4.7: N hidden states ("canonical
keyframes"), a multivariate Gaussian emission per state, and for a keyframe
sequence x_1..x_T the likelihood ::

    P(X) = Σ_paths π[s_1] N(x_1; μ_s1, Σ_s1) Π_t T[s_{t-1}, s_t] N(x_t; μ_st, Σ_st) ζ[s_T]

Conventions
-----------
* ``startprob_`` π, shape (N,), sums to 1.
* ``transmat_`` T, shape (N, N), **rows are the from-state**: ``T[i, j] = P(s_t = j | s_{t-1} = i)``.
* ``endprob_`` ζ, shape (N,): the expected occupancy of each state at the last
  keyframe of a training sequence, averaged over sequences (plus pseudo-count),
  so it sums to 1 like π.  It is a weight on the last state, not a per-step
  stopping probability.  A model without terminal term (``from_params`` with
  ``endprob=None``) has ``endprob_ = ones(N)`` and ``has_endprob_ = False``.
* ``means_`` (N, D) and ``covars_`` (N, D, D) are in the data's original units;
  ``covars_`` is (N, D, D) also for ``covariance="diag"`` (diagonal matrices).
* Fitting standardises every feature (``feature_mean_``, ``feature_scale_``;
  a constant feature gets scale 1); all likelihoods (``score``, ``forward``,
  ``log_emission``) are densities of the data in original units.

Parameters are read-only arrays; assigning a new array to one of them drops
the cached Cholesky factors, which are otherwise computed once.
Model selection by BIC is :mod:`keylfd.hmm.selection`; both are exported by :mod:`keylfd.hmm`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from keylfd.hmm import _em as hmm_em
from keylfd.hmm import _init as hmm_init
from keylfd import tally
from keylfd.errors import DataError, FormatError, InvalidChoiceError, NotFittedError
from keylfd.hmm._cache import Cache, build_cache
from keylfd.hmm._checks import (check_array_names, check_frames, check_params, check_random_state,
                                check_saved_arrays, check_sequences)
from keylfd.ranges import check_float, check_int

COVARIANCES = ("full", "diag")
_PARAM_NAMES = ("startprob", "transmat", "endprob", "has_endprob", "means", "covars", "feature_mean",
                "feature_scale")
RandomState = int | np.random.Generator | None


class _Param:
    """A fitted array attribute: read-only, and replacing it invalidates the cache."""

    def __set_name__(self, owner: type, name: str) -> None:
        self.name = name
        self.private = "_p_" + name

    def __get__(self, obj: object, objtype: type | None = None) -> np.ndarray:
        if obj is None:
            return self  # type: ignore[return-value]
        value = obj.__dict__.get(self.private)
        if value is None:
            raise NotFittedError(f"GaussianHMM.{self.name} is not available: "
                                 "call fit() or from_params() first")
        return value

    def __set__(self, obj: object, value: np.ndarray) -> None:
        arr = np.array(value, dtype=np.float64, copy=True)
        arr.flags.writeable = False
        obj.__dict__[self.private] = arr
        obj.__dict__["_cache"] = None


def _clean(logB: np.ndarray) -> np.ndarray:
    """NaN from an overflowed distance (inf - inf) is a density of 0."""
    return np.where(np.isnan(logB), -np.inf, logB)


def count_params(n_states: int, n_features: int, covariance: str, has_endprob: bool = True) -> int:
    """Free parameters of an HMM: π (N-1), T (N(N-1)), ζ (N-1 or 0), means N·D, covariances."""
    N, D = n_states, n_features
    cov = N * D * (D + 1) // 2 if covariance == "full" else N * D
    return (N - 1) + N * (N - 1) + (N - 1 if has_endprob else 0) + N * D + cov


class GaussianHMM:
    """HMM with multivariate Gaussian emissions and terminal probabilities.

    Parameters
    ----------
    n_states : int
        Number of hidden states N (>= 1).  More states than training keyframes
        is allowed: the surplus states start as copies of others.
    covariance : {"full", "diag"}
        Emission covariance type; the paper uses full.
    reg_covar : float
        Ridge in standardised units (> 0).  Each M-step sets
        Σ_i = (S_i + ψ I) / n_i with ψ = reg_covar · n_frames / N, i.e. a ridge of
        exactly ``reg_covar`` for a state holding the average number of keyframes
        and a larger one for rarely visited states.  This is the exact M-step of
        the penalty −½ ψ tr(Σ_i⁻¹), so EM stays monotone (see ``history_``).
    n_iter : int
        Maximum number of Baum–Welch iterations (>= 1).
    tol : float
        Convergence when the objective gains less than ``tol`` per keyframe.
    pseudocount : float
        Dirichlet pseudo-count (> 0) added to the expected counts of π, each row
        of T and ζ, so that no probability is ever exactly 0.
    random_state : int, numpy Generator or None
        Seeds the k-means initialisation (centroids uniform in the bounding box).

    A state whose expected occupancy falls below ``hmm_em.MIN_OCCUPANCY``
    keyframes is re-seeded at the worst-explained keyframe (with the mean
    covariance of the other states) instead of becoming 0/0.  Fitting runs with
    BLAS/OpenMP limited to one thread (see ``hmm_init.single_thread``).

    Attributes (after ``fit``)
    --------------------------
    startprob_, transmat_, endprob_, has_endprob_, means_, covars_ : see module docstring.
    n_features_ : int
    feature_mean_, feature_scale_ : array, shape (D,)
        Standardisation applied internally, z = (x - mean) / scale.
    history_ : list of float
        The MAP objective (log-likelihood in original units + log-prior, see
        :func:`keylfd.hmm._em.baum_welch`) of every parameter set visited; it is
        non-decreasing except at re-seeds (``n_reseeds_``).  The last entry belongs
        to the fitted parameters.
    log_likelihood_ : float
        Σ_k score(X_k) over the training sequences.
    n_iter_, converged_, n_reseeds_ : int, bool, int
    """

    startprob_ = _Param()
    transmat_ = _Param()
    endprob_ = _Param()
    means_ = _Param()
    covars_ = _Param()
    feature_mean_ = _Param()
    feature_scale_ = _Param()

    def __init__(self, n_states: int, covariance: str = "full", reg_covar: float = 1e-3, n_iter: int = 100,
                 tol: float = 1e-4, pseudocount: float = 1e-2, random_state: RandomState = None):
        check_int(n_states, "n_states", 1)
        if covariance not in COVARIANCES:
            raise InvalidChoiceError("covariance", covariance, COVARIANCES)
        for name, value, strict in (("reg_covar", reg_covar, True), ("tol", tol, False),
                                    ("pseudocount", pseudocount, True)):
            check_float(value, name, 0.0, low_open=strict)
        check_int(n_iter, "n_iter", 1)
        check_random_state(random_state)
        self.n_states = int(n_states)
        self.covariance = covariance
        self.reg_covar = float(reg_covar)
        self.n_iter = int(n_iter)
        self.tol = float(tol)
        self.pseudocount = float(pseudocount)
        self.random_state = random_state
        self._cache: Cache | None = None

    # ------------------------------------------------------------------ fitting

    def fit(self, sequences: Sequence[np.ndarray]) -> "GaussianHMM":
        """Fit by one k-means initialisation followed by MAP Baum–Welch; returns self.

        k-means (scikit-learn, one run) starts from centroids drawn uniformly in
        the bounding box of the standardised keyframes; the initial π, T and ζ
        are the cluster-label counts at first frames, between consecutive frames
        and at last frames, plus ``pseudocount``.  Baum–Welch then runs in log
        space with β at each sequence's last keyframe = log ζ, exactly as
        :meth:`score` uses ζ; ζ is re-estimated like π, from the expected
        occupancy at the last keyframes.

        Parameters
        ----------
        sequences : list of array, shape (T_k, D)
            Keyframe sequences of possibly different lengths (T_k >= 1).
        """
        return self._fit_checked(check_sequences(sequences))

    def _fit_checked(self, seqs: list[np.ndarray]) -> "GaussianHMM":
        tally.record("baum_welch")
        allx = np.concatenate(seqs)
        mean = allx.mean(axis=0)
        scale = allx.std(axis=0)
        # Constant (or float-noise-constant) features would blow noise up to unit variance.
        scale = np.where(scale > 1e-9 * np.maximum(1.0, np.abs(mean)), scale, 1.0)
        batch = hmm_em.Batch.from_sequences([(s - mean) / scale for s in seqs])
        psi = self.reg_covar * len(allx) / self.n_states
        full = self.covariance == "full"
        rng = np.random.default_rng(self.random_state)
        with hmm_init.single_thread():
            init = hmm_init.kmeans_init(batch, self.n_states, rng, psi, self.pseudocount, full)
            res = hmm_em.baum_welch(batch, init, psi=psi, pseudocount=self.pseudocount, n_iter=self.n_iter,
                                    tol=self.tol)
        p = res.params
        if not (np.isfinite(res.history).all() and all(np.isfinite(a).all() for a in vars(p).values())):
            raise FloatingPointError("GaussianHMM.fit: Baum-Welch produced non-finite values")
        covars = p.covars if full else np.einsum("nd,de->nde", p.covars, np.eye(allx.shape[1]))
        self._set_params(p.pi, p.T, p.zeta, True, mean + scale * p.means, covars * np.outer(scale, scale),
                         mean, scale)
        jacobian = float(np.log(scale).sum())
        self.history_ = [h - len(allx) * jacobian for h in res.history]
        self.log_likelihood_ = float(res.log_likelihoods.sum()) - len(allx) * jacobian
        self.n_iter_, self.converged_, self.n_reseeds_ = res.n_iter, res.converged, res.n_reseeds
        return self

    def _set_params(self, pi: np.ndarray, T: np.ndarray, zeta: np.ndarray, has_endprob: bool,
                    means: np.ndarray, covars: np.ndarray, mean: np.ndarray, scale: np.ndarray) -> None:
        self.startprob_, self.transmat_, self.endprob_ = pi, T, zeta
        self.means_, self.covars_ = means, covars
        self.feature_mean_, self.feature_scale_ = mean, scale
        self.has_endprob_ = bool(has_endprob)
        self.n_features_ = int(self.means_.shape[1])

    @classmethod
    def from_params(cls, startprob: np.ndarray, transmat: np.ndarray, endprob: np.ndarray | None,
                    means: np.ndarray, covars: np.ndarray) -> "GaussianHMM":
        """A model with exactly the given parameters (no standardisation, no regularisation).

        ``covars`` of shape (N, D, D) gives a full model, shape (N, D) (variances)
        a diagonal one.  ``endprob=None`` means no terminal term (ζ = 1 for every
        state): ``score`` is then the plain forward likelihood.  Otherwise ``endprob``
        holds weights in [0, 1] (not necessarily summing to 1).  π and every row of
        T must sum to 1 and covariances be symmetric positive definite; anything
        else raises :class:`DataError`.
        """
        means = np.array(means, dtype=np.float64)
        if means.ndim != 2 or 0 in means.shape:
            raise DataError(f"means: expected shape (n_states, n_features), got {means.shape}")
        N, D = means.shape
        covars = np.array(covars, dtype=np.float64)
        if covars.shape == (N, D):
            covariance, covars = "diag", np.einsum("nd,de->nde", covars, np.eye(D))
        elif covars.shape == (N, D, D):
            covariance = "full"
        else:
            raise DataError(f"covars: expected shape ({N}, {D}, {D}) or ({N}, {D}), got {covars.shape}")
        model = cls(N, covariance=covariance)
        pi, T, zeta, has, means, covars = check_params(startprob, transmat, endprob, means, covars)
        model._set_params(pi, T, zeta, has, means, covars, np.zeros(D), np.ones(D))
        model._prepare()  # raises DataError now for covariances that are not positive definite
        return model

    def _prepare(self) -> Cache:
        """Cholesky factors etc. from the public parameters (once; redone after any assignment)."""
        cache = self.__dict__.get("_cache")
        if cache is None:
            cache = build_cache(self.startprob_, self.transmat_, self.endprob_, self.means_, self.covars_,
                                self.feature_mean_, self.feature_scale_, self.covariance == "diag")
            self.__dict__["_cache"] = cache
        return cache

    def _fitted(self) -> Cache:
        if self.__dict__.get("_p_means_") is None:
            raise NotFittedError("GaussianHMM: not fitted, call fit() or from_params() first")
        return self._prepare()

    # ------------------------------------------------------------------ inference

    def _log_b(self, X: np.ndarray, what: str = "X") -> tuple[Cache, np.ndarray]:
        c = self._fitted()
        X = check_frames(np.asarray(X, dtype=np.float64), self.n_features_, what)
        # Absurd but finite inputs (|x| ~ 1e200) overflow the Mahalanobis distance: density 0, see _clean.
        with np.errstate(over="ignore", invalid="ignore"):
            return c, hmm_em.log_gauss(X - c.center, c.W, c.b, c.log_norm)

    def log_emission(self, X: np.ndarray) -> np.ndarray:
        """log N(x_t; μ_i, Σ_i), array shape (T, N), for X of shape (T, D) in original units."""
        return _clean(self._log_b(X)[1])

    def marginal(self, features: Sequence[int]) -> GaussianHMM:
        """The same chain with the emissions' marginals on ``features`` (distinct indices into D).

        The marginal of a Gaussian is the Gaussian of the sub-vector: means ``means_[:, f]``,
        covariances ``covars_[:, f][:, :, f]``, with the same standardisation, so its
        ``log_emission`` of ``X[:, f]`` is the density of those features alone.
        """
        c = self._fitted()
        f = [int(i) for i in features]
        if not f or len(set(f)) != len(f) or min(f) < 0 or max(f) >= self.n_features_:
            raise DataError(f"features: expected distinct indices in 0..{self.n_features_ - 1}, "
                            f"got {features!r}")
        model = GaussianHMM(self.n_states, self.covariance, self.reg_covar, self.n_iter, self.tol,
                            self.pseudocount)
        pi, T, zeta = c.probs
        model._set_params(pi, T, zeta, self.has_endprob_, self.means_[:, f], self.covars_[:, f][:, :, f],
                          self.feature_mean_[f], self.feature_scale_[f])
        model._prepare()
        return model

    def forward(self, X: np.ndarray) -> np.ndarray:
        """Log forward table log α, shape (T, N), **without** the terminal term (for online monitoring).

        ``α[t, i] = P(x_1..x_t, s_t = i)``; ``score(X) == logsumexp(forward(X)[-1] + log(endprob_))``.
        """
        c, logB = self._log_b(X)
        with np.errstate(divide="ignore"):
            return hmm_em.forward(_clean(logB)[None], c.log_pi, c.log_T)[0]

    def score(self, X: np.ndarray) -> float:
        """log P(X) with the terminal term, X shape (T, D) in original units (forward algorithm)."""
        c, logB = self._log_b(X)
        if c.renorm_every:
            value = hmm_em.score_positive(logB, *c.probs, c.renorm_every)
            if math.isfinite(value):
                return value
        with np.errstate(divide="ignore"):
            alpha = hmm_em.forward(_clean(logB)[None], c.log_pi, c.log_T)
            return float(hmm_em.lse_rows(alpha[0, -1] + c.log_zeta))

    def predict(self, X: np.ndarray) -> np.ndarray:
        """Viterbi state path, int array shape (T,), including π, T and the terminal term ζ."""
        c, logB = self._log_b(X)
        with np.errstate(divide="ignore"):
            return hmm_em.viterbi(_clean(logB), c.log_pi, c.log_T, c.log_zeta)[0]

    def sample_path(self, random_state: RandomState = None, max_len: int = 100) -> np.ndarray:
        """Sample a state path, int array shape (T,), 1 <= T <= max_len.

        s_1 ~ π; after each state s the path stops with probability ζ[s]
        (ζ read as a per-state stopping probability; for a left-to-right skill
        ζ ≈ 1 at the final state and ≈ 0 elsewhere), otherwise s' ~ T[s].
        Without a terminal term (``has_endprob_`` False) the path has max_len states.
        """
        self._fitted()
        check_random_state(random_state)
        check_int(max_len, "max_len", 1)
        rng = np.random.default_rng(random_state)
        N = self.n_states
        path = [int(rng.choice(N, p=self.startprob_))]
        while len(path) < max_len and not (self.has_endprob_ and rng.random() < self.endprob_[path[-1]]):
            path.append(int(rng.choice(N, p=self.transmat_[path[-1]])))
        return np.array(path, dtype=np.intp)

    def sample(self, random_state: RandomState = None, max_len: int = 100,
               path: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Sample keyframes along ``path`` (default: :meth:`sample_path`); returns (X (T, D), path (T,))."""
        c = self._fitted()
        rng = np.random.default_rng(random_state)
        if path is None:
            path = self.sample_path(rng, max_len)
        path = np.asarray(path)
        if path.ndim != 1 or len(path) == 0 or not np.issubdtype(path.dtype, np.integer) or \
                (path < 0).any() or (path >= self.n_states).any():
            raise DataError(f"path: expected a non-empty 1-D array of state indices in [0, {self.n_states})")
        noise = rng.standard_normal((len(path), self.n_features_))
        return self.means_[path] + np.einsum("tij,tj->ti", c.chol[path], noise), path

    # ------------------------------------------------------------------ model size and persistence

    def n_free_params(self) -> int:
        """Free parameters for BIC: π (N-1), T (N(N-1)), ζ (N-1, 0 without), means N·D, covariances."""
        self._fitted()
        return count_params(self.n_states, self.n_features_, self.covariance, self.has_endprob_)

    def get_hyperparams(self) -> dict:
        """Constructor arguments as a JSON-able dict (a Generator random_state is stored as None)."""
        rs = self.random_state
        return {"n_states": self.n_states, "covariance": self.covariance, "reg_covar": self.reg_covar,
                "n_iter": self.n_iter, "tol": self.tol, "pseudocount": self.pseudocount,
                "random_state": int(rs) if isinstance(rs, (int, np.integer)) else None}

    def get_params_arrays(self) -> dict[str, np.ndarray]:
        """All fitted arrays (float64) incl. standardisation; ``has_endprob`` is a 0-d 1.0/0.0."""
        self._fitted()
        return {"startprob": self.startprob_.copy(), "transmat": self.transmat_.copy(),
                "endprob": self.endprob_.copy(), "has_endprob": np.array(float(self.has_endprob_)),
                "means": self.means_.copy(), "covars": self.covars_.copy(),
                "feature_mean": self.feature_mean_.copy(), "feature_scale": self.feature_scale_.copy()}

    @classmethod
    def from_arrays(cls, hyperparams: dict, arrays: dict) -> "GaussianHMM":
        """Inverse of (:meth:`get_hyperparams`, :meth:`get_params_arrays`); scores are bit-identical."""
        if not isinstance(hyperparams, dict) or not isinstance(arrays, dict):
            raise FormatError("GaussianHMM.from_arrays: expected two dicts (hyperparams, arrays)")
        check_array_names(arrays, _PARAM_NAMES)
        try:
            model = cls(**hyperparams)
        except TypeError as exc:
            raise FormatError(f"GaussianHMM hyperparameters: {exc}") from None
        a = check_saved_arrays(arrays, _PARAM_NAMES, model.n_states)
        endprob = a["endprob"] if bool(a["has_endprob"]) else None
        pi, T, zeta, has, means, covars = check_params(a["startprob"], a["transmat"], endprob, a["means"],
                                                       a["covars"])
        model._set_params(pi, T, zeta, has, means, covars, a["feature_mean"], a["feature_scale"])
        model._prepare()
        return model


__all__ = ["COVARIANCES", "GaussianHMM", "count_params"]
