"""What :class:`keylfd.hmm.GaussianHMM` derives once from its parameters for fast scoring.

The Cholesky factors are taken of the covariances in standardised units
(better conditioned when features have very different scales), and folded with
the standardisation into one whitening per state in original units, so that the
log emission densities of a sequence are one matrix product.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from keylfd.hmm import _em as hmm_em
from keylfd.errors import DataError


@dataclass(frozen=True)
class Cache:
    """Derived, read-only quantities; rebuilt whenever a parameter is assigned."""

    probs: tuple[np.ndarray, np.ndarray, np.ndarray]  # π, T, ζ
    log_pi: np.ndarray
    log_T: np.ndarray
    log_zeta: np.ndarray
    center: np.ndarray  # (D,) subtracted before whitening, for accuracy
    W: np.ndarray  # whitening in original units, see hmm_em.log_gauss
    b: np.ndarray
    log_norm: np.ndarray  # (N,) incl. the standardisation's Jacobian -Σ log scale
    chol: np.ndarray  # (N, D, D) Cholesky factors of covars_ (original units), for sampling
    renorm_every: int  # 0: some probability is 0, use the log-space recursion


def build_cache(startprob: np.ndarray, transmat: np.ndarray, endprob: np.ndarray, means: np.ndarray,
                covars: np.ndarray, mean: np.ndarray, scale: np.ndarray, diag: bool) -> Cache:
    """Cache of a model; raises :class:`DataError` for inconsistent shapes or covariances that are not PD.

    ``means`` (N, D), ``covars`` (N, D, D) in original units; ``mean``/``scale`` (D,)
    the standardisation z = (x - mean) / scale.
    """
    N, D = means.shape
    if covars.shape != (N, D, D) or mean.shape != (D,) or scale.shape != (D,) or (scale <= 0).any():
        raise DataError(f"covars/feature_mean/feature_scale: inconsistent shapes {covars.shape}, "
                        f"{mean.shape}, {scale.shape} for means {means.shape}")
    cov_z = covars / np.outer(scale, scale)
    try:
        chol_z = np.linalg.cholesky(cov_z)
    except np.linalg.LinAlgError:
        bad = [i for i in range(N) if np.linalg.eigvalsh(cov_z[i]).min() <= 0]
        raise DataError(f"covars: state(s) {bad} are not positive definite") from None
    if diag:
        if np.any(covars[:, ~np.eye(D, dtype=bool)] != 0):
            raise DataError("covars: a diagonal model needs diagonal covariance matrices")
        W = 1.0 / (np.diagonal(chol_z, axis1=1, axis2=2) * scale)
        b = W * (means - mean)
    else:
        W = hmm_em.tri_inv(chol_z) / scale
        b = np.matmul(W, (means - mean)[:, :, None])[:, :, 0].reshape(-1)
        W = hmm_em.stack_whitening(W)
    log_norm = (-0.5 * D * np.log(2 * np.pi) - np.log(np.diagonal(chol_z, axis1=1, axis2=2)).sum(axis=1)
                - np.log(scale).sum())
    probs = (startprob, transmat, endprob)
    with np.errstate(divide="ignore"):
        logs = [np.log(p) for p in probs]
    smallest = min(float(p.min()) for p in probs)
    # The forward mass shrinks by at most `smallest` per step: renormalise long before e^-700.
    renorm = 0 if smallest <= 0 else int(min(64, max(1, 600 // max(-np.log(smallest), 1e-9))))
    return Cache(probs, logs[0], logs[1], logs[2], mean, W, b, log_norm, chol_z * scale[None, :, None],
                 renorm)
