"""Numerical core of :class:`keylfd.hmm.GaussianHMM`: log-space kernels and MAP Baum–Welch.

Nothing here validates its input; :mod:`keylfd.hmm` does that once at the
public API so that the inner loops stay lean.  Every kernel works on a batch of
``K`` sequences padded to a common length ``L``:

* ``logB``, array, shape (K, L, N): log emission densities (padding: any finite value),
* ``lengths``, int array, shape (K,): the true lengths (>= 1),
* ``log_pi`` (N,), ``log_T`` (N, N) with rows = from-state, ``log_zeta`` (N,).

Log-sum-exp is written out with a max shift (no :func:`scipy.special.logsumexp`,
whose overhead dominates on arrays of a few dozen entries); ``-inf`` entries
(zero probabilities of a :meth:`~keylfd.hmm.GaussianHMM.from_params` model) are
exact, never NaN.

Baum–Welch works in standardised units (z = (x - mean) / scale) and maximises
the MAP objective documented in :func:`baum_welch`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg.lapack import dtrtri

#: Replaces a max of ``-inf`` in the max shift so that ``-inf - max`` stays ``-inf`` (not NaN).
_FLOOR = -1e300
_LOG_2PI = float(np.log(2.0 * np.pi))
#: A state whose expected occupancy falls below this many keyframes is re-seeded.
MIN_OCCUPANCY = 1e-3


# --------------------------------------------------------------------------- kernels


def tri_inv(chol: np.ndarray) -> np.ndarray:
    """Inverses of lower-triangular matrices, shape (N, D, D).

    LAPACK trtri, much faster than inv on a stack.
    """
    out = np.empty_like(chol)
    for i, c in enumerate(chol):
        out[i], info = dtrtri(c, lower=1)
        if info != 0:
            raise np.linalg.LinAlgError(f"singular Cholesky factor of state {i}")
    return out


def stack_whitening(W: np.ndarray) -> np.ndarray:
    """Full whitenings (N, D, D) side by side, shape (D, N*D).

    ``x @ Wcat`` then whitens x for every state.
    """
    N, D, _ = W.shape
    return np.ascontiguousarray(W.transpose(2, 0, 1).reshape(D, N * D))


def log_gauss(X: np.ndarray, W: np.ndarray, b: np.ndarray, log_norm: np.ndarray) -> np.ndarray:
    """Log Gaussian densities of frames ``X`` (n, D) under every state, shape (n, N).

    Full covariances: ``W`` is :func:`stack_whitening` of the per-state whitening
    (shape (D, N*D)) and ``b`` (N*D,), so that ``y_i = W_i x - b_i`` ~ N(0, I).
    Diagonal: ``W`` and ``b`` have shape (N, D) and ``y_i = W_i * x - b_i``.
    ``log_norm`` (N,) holds the log normalising constants including any Jacobian.
    """
    N = log_norm.shape[0]
    if b.ndim == 1:
        Y = X @ W
        Y -= b
    else:
        Y = X[:, None, :] * W
        Y -= b
    Y *= Y
    return log_norm - 0.5 * Y.reshape(X.shape[0], N, -1).sum(axis=2)


def score_positive(logB: np.ndarray, pi: np.ndarray, T: np.ndarray, zeta: np.ndarray,
                   renorm_every: int) -> float:
    """log P of one sequence, ``logB`` (T, N), for a model whose π, T and ζ are all > 0.

    Scaled forward recursion in probability space (a frame-wise max shift turns
    emissions into numbers in (0, 1]).  With every T entry >= t_min > 0 the mass
    shrinks by at most t_min per step, so renormalising every ``renorm_every``
    steps (chosen from t_min) never underflows; the result equals the log-space
    recursion up to terms below e^-700 of the total.  Returns NaN (for the
    caller to fall back to the log-space recursion) if a frame has no finite
    density.
    """
    shift = logB.max(axis=1)
    shift_sum = float(shift.sum())
    if not math.isfinite(shift_sum):
        return math.nan
    B = np.exp(logB - shift[:, None])
    a = pi * B[0]
    total = 0.0
    for t in range(1, B.shape[0]):
        if t % renorm_every == 0:
            s = a.sum()
            a = a / s
            total += math.log(s)
        a = (a @ T) * B[t]
    return total + math.log(a @ zeta) + shift_sum


def forward(logB: np.ndarray, log_pi: np.ndarray, log_T: np.ndarray,
            T: np.ndarray | None = None) -> np.ndarray:
    """Log forward variables log α, shape (K, L, N), without the terminal term.

    With ``T`` (= exp(log_T), every entry > 0) the step is
    ``log(exp(α - max α) @ T) + max α``: exact up to terms below e^-745 of the
    largest, and no (N, N) temporary.  Without it the log-sum-exp is taken
    pairwise, which is exact also for zero probabilities.
    """
    K, L, N = logB.shape
    alpha = np.empty_like(logB)
    alpha[:, 0] = log_pi + logB[:, 0]
    for t in range(1, L):
        prev = alpha[:, t - 1]
        if T is not None:
            m = prev.max(axis=1, keepdims=True)
            alpha[:, t] = np.log(np.exp(prev - m) @ T) + m + logB[:, t]
        else:
            s = prev[:, :, None] + log_T  # (K, from, to)
            m = np.maximum(s.max(axis=1), _FLOOR)
            alpha[:, t] = np.log(np.exp(s - m[:, None, :]).sum(axis=1)) + m + logB[:, t]
    return alpha


def backward(logB: np.ndarray, lengths: np.ndarray, T: np.ndarray, log_zeta: np.ndarray) -> np.ndarray:
    """Log backward variables log β, shape (K, L, N); β at each sequence's last frame is log ζ.

    For fitting only: ``T`` (every entry > 0) is used as in :func:`forward`.
    """
    K, L, N = logB.shape
    beta = np.empty_like(logB)
    beta[:, L - 1] = log_zeta
    last = lengths - 1
    Tt = T.T
    for t in range(L - 2, -1, -1):
        nb = logB[:, t + 1] + beta[:, t + 1]
        m = nb.max(axis=1, keepdims=True)
        rec = np.log(np.exp(nb - m) @ Tt) + m
        beta[:, t] = np.where((last == t)[:, None], log_zeta, rec)
    return beta


def lse_rows(a: np.ndarray) -> np.ndarray:
    """log Σ exp over the last axis, with ``-inf`` rows giving ``-inf``."""
    m = np.maximum(a.max(axis=-1), _FLOOR)
    return np.log(np.exp(a - m[..., None]).sum(axis=-1)) + m


def viterbi(logB: np.ndarray, log_pi: np.ndarray, log_T: np.ndarray,
            log_zeta: np.ndarray) -> tuple[np.ndarray, float]:
    """Most probable state path of one sequence, ``logB`` shape (T, N), including the terminal term."""
    T_len, N = logB.shape
    delta = log_pi + logB[0]
    back = np.zeros((T_len, N), dtype=np.intp)
    for t in range(1, T_len):
        s = delta[:, None] + log_T
        back[t] = s.argmax(axis=0)
        delta = s[back[t], np.arange(N)] + logB[t]
    delta = delta + log_zeta
    path = np.empty(T_len, dtype=np.intp)
    path[-1] = int(delta.argmax())
    for t in range(T_len - 1, 0, -1):
        path[t - 1] = back[t, path[t]]
    return path, float(delta[path[-1]])


# --------------------------------------------------------------------------- Baum–Welch


@dataclass(frozen=True)
class Batch:
    """All training sequences, standardised, flat and padded.

    ``Z`` (n, D) all frames; ``seq``/``pos`` (n,) their sequence index and time;
    ``lengths`` (K,); ``pair`` (K, L-1) the transition t -> t+1 exists;
    ``first``/``last`` (K,) flat indices of each sequence's first and last frame.
    """

    Z: np.ndarray
    seq: np.ndarray
    pos: np.ndarray
    lengths: np.ndarray
    pair: np.ndarray
    first: np.ndarray
    last: np.ndarray

    @classmethod
    def from_sequences(cls, seqs: list[np.ndarray]) -> "Batch":
        lengths = np.array([len(s) for s in seqs], dtype=np.intp)
        ends = np.cumsum(lengths)
        seq = np.repeat(np.arange(len(seqs)), lengths)
        pos = np.arange(ends[-1]) - np.repeat(ends - lengths, lengths)
        L = int(lengths.max())
        t = np.arange(L)
        return cls(np.concatenate(seqs), seq, pos, lengths, t[None, :-1] + 1 < lengths[:, None],
                   ends - lengths, ends - 1)


@dataclass
class Params:
    """HMM parameters in standardised units; ``covars`` (N, D, D) full or (N, D) diagonal variances."""

    pi: np.ndarray
    T: np.ndarray
    zeta: np.ndarray
    means: np.ndarray
    covars: np.ndarray


@dataclass(frozen=True)
class FitResult:
    """Outcome of :func:`baum_welch`; ``log_likelihoods`` (K,) are in standardised units."""

    params: Params
    history: list[float]
    log_likelihoods: np.ndarray
    n_iter: int
    converged: bool
    n_reseeds: int


def _whitening(covars: np.ndarray, means: np.ndarray):
    """Whitening W, offsets b, log normalisers and tr(Σ⁻¹) per state (standardised units)."""
    D = means.shape[1]
    if covars.ndim == 3:
        chol = np.linalg.cholesky(covars)
        W = tri_inv(chol)
        log_det_half = np.log(np.diagonal(chol, axis1=1, axis2=2)).sum(axis=1)
        b = np.matmul(W, means[:, :, None])[:, :, 0].reshape(-1)
        tr_inv = np.einsum("ijk,ijk->i", W, W)
        W = stack_whitening(W)
    else:
        W = 1.0 / np.sqrt(covars)
        log_det_half = 0.5 * np.log(covars).sum(axis=1)
        b = W * means
        tr_inv = (W * W).sum(axis=1)
    return W, b, -0.5 * D * _LOG_2PI - log_det_half, tr_inv


def _e_step(batch: Batch, p: Params, psi: float, pseudocount: float):
    W, b, log_norm, tr_inv = _whitening(p.covars, p.means)
    logB_flat = log_gauss(batch.Z, W, b, log_norm)
    K, L = len(batch.lengths), int(batch.lengths.max())
    N = p.pi.shape[0]
    logB = np.zeros((K, L, N))
    logB[batch.seq, batch.pos] = logB_flat
    log_pi, log_T, log_zeta = np.log(p.pi), np.log(p.T), np.log(p.zeta)
    alpha = forward(logB, log_pi, log_T, p.T)
    beta = backward(logB, batch.lengths, p.T, log_zeta)
    logP = lse_rows(alpha[batch.seq[batch.last], batch.pos[batch.last]] + log_zeta)
    lg = alpha[batch.seq, batch.pos] + beta[batch.seq, batch.pos] - logP[batch.seq, None]
    gamma = np.exp(lg)  # (n, N)
    if L > 1:
        nb = logB[:, 1:] + beta[:, 1:]
        s = alpha[:, :-1, :, None] + log_T + nb[:, :, None, :] - logP[:, None, None, None]
        s = np.where(batch.pair[:, :, None, None], s, -np.inf)
        xi = np.exp(s).sum(axis=(0, 1))
    else:
        xi = np.zeros((N, N))
    log_prior = pseudocount * (log_pi.sum() + log_T.sum() + log_zeta.sum()) - 0.5 * psi * tr_inv.sum()
    objective = float(logP.sum() + log_prior)
    return gamma, xi, logB_flat, logP, objective


def _m_step(batch: Batch, gamma, xi, logB_flat, psi: float, pseudocount: float, prev: Params,
            may_reseed: np.ndarray) -> tuple[Params, np.ndarray]:
    """Exact MAP M-step; returns the new parameters and the indices of re-seeded states.

    A state with less than MIN_OCCUPANCY expected keyframes would become 0/0: it
    is re-seeded at the worst-explained keyframe (with the average covariance
    of the living states) if ``may_reseed`` allows, else it keeps its previous
    Gaussian, which cannot lower the objective (a generalised-EM step).
    """
    Z = batch.Z
    full = prev.covars.ndim == 3
    n_k = gamma.sum(axis=0)
    pi = gamma[batch.first].sum(axis=0) + pseudocount
    zeta = gamma[batch.last].sum(axis=0) + pseudocount
    T = xi + pseudocount
    dead = np.flatnonzero(n_k < MIN_OCCUPANCY)
    alive = np.flatnonzero(n_k >= MIN_OCCUPANCY)
    safe_n = np.where(n_k < MIN_OCCUPANCY, 1.0, n_k)
    means = (gamma.T @ Z) / safe_n[:, None]
    diff = (Z[None, :, :] - means[:, None, :]) * np.sqrt(gamma.T)[:, :, None]  # (N, n, D)
    if full:
        covars = np.matmul(diff.transpose(0, 2, 1), diff)
        covars = 0.5 * (covars + covars.transpose(0, 2, 1))  # exactly symmetric, for storage checks
        idx = np.arange(Z.shape[1])
        covars[:, idx, idx] += psi
        covars /= safe_n[:, None, None]
    else:
        covars = ((diff * diff).sum(axis=1) + psi) / safe_n[:, None]
    reseed = dead[may_reseed[dead]]
    frozen = dead[~may_reseed[dead]]
    means[frozen], covars[frozen] = prev.means[frozen], prev.covars[frozen]
    if reseed.size:
        worst = np.argsort(logB_flat.max(axis=1))
        means[reseed] = Z[worst[np.arange(reseed.size) % len(worst)]]
        covars[reseed] = covars[alive].mean(axis=0)
    return Params(pi / pi.sum(), T / T.sum(axis=1, keepdims=True), zeta / zeta.sum(), means, covars), reseed


def baum_welch(batch: Batch, params: Params, *, psi: float, pseudocount: float, n_iter: int,
               tol: float) -> FitResult:
    """MAP Baum–Welch with terminal probabilities, in standardised units.

    The objective it increases monotonically (recorded in ``history``, one value
    per visited parameter set, the last for the returned parameters) is::

        Σ_k log P(Z_k) + c (Σ log π + Σ log T + Σ log ζ) − ½ ψ Σ_i tr(Σ_i⁻¹)

    i.e. the log-likelihood with terminal term plus the log of Dirichlet(1 + c)
    priors on π, every row of T and ζ, and the inverse-Wishart-type penalty
    −½ tr(ψ I Σ_i⁻¹) on every covariance, whose exact M-step is
    Σ_i = (S_i + ψ I) / n_i (a ridge on the diagonal).  The only steps that may
    decrease it are re-seeds of dead states (counted in ``n_reseeds``, at most
    one per state and fit, so that a state the data do not want cannot
    oscillate); the convergence test (gain < ``tol`` per keyframe) is skipped
    right after one.
    """
    n_frames = batch.Z.shape[0]
    may_reseed = np.ones(params.pi.shape[0], dtype=bool)
    history: list[float] = []
    converged = False
    reseeded = 0
    n_reseeds = 0
    it = 0
    while True:
        gamma, xi, logB_flat, logP, objective = _e_step(batch, params, psi, pseudocount)
        history.append(objective)
        if len(history) > 1 and not reseeded and history[-1] - history[-2] < tol * n_frames:
            converged = True
            break
        if it == n_iter:
            break
        params, reseeded_states = _m_step(batch, gamma, xi, logB_flat, psi, pseudocount, params, may_reseed)
        may_reseed[reseeded_states] = False
        reseeded = reseeded_states.size
        n_reseeds += reseeded
        it += 1
    return FitResult(params, history, logP, it, converged, n_reseeds)
