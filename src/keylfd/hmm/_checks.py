"""Input validation of :mod:`keylfd.hmm`, done once at the public API (never in inner loops)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from keylfd.errors import DataError, FormatError


def check_random_state(random_state: object) -> None:
    """Accept an int, a :class:`numpy.random.Generator` or None, else :class:`DataError`."""
    if not (random_state is None or isinstance(random_state, np.random.Generator)
            or (isinstance(random_state, (int, np.integer)) and not isinstance(random_state, bool))):
        raise DataError(f"random_state: expected an int, a numpy Generator or None, got {random_state!r}")


def check_sequences(sequences: object, n_features: int | None = None,
                    what: str = "sequences") -> list[np.ndarray]:
    """Validate a list of keyframe sequences, each array-like of shape (T_k, D); return float64 arrays.

    Raises :class:`DataError` naming the sequence (and keyframe) for an empty
    list, a sequence that is not 2-D or has no keyframes, a feature count that
    differs from the first sequence's (or from ``n_features``), or NaN/inf.
    """
    if isinstance(sequences, np.ndarray) or not isinstance(sequences, Sequence) or isinstance(sequences, str):
        raise DataError(f"{what}: expected a list of arrays of shape (n_keyframes, n_features)")
    if len(sequences) == 0:
        raise DataError(f"{what}: the list of sequences is empty")
    out = []
    for k, seq in enumerate(sequences):
        try:
            arr = np.asarray(seq, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise DataError(f"{what}[{k}]: not a numeric array ({exc})") from None
        if n_features is not None:
            out.append(check_frames(arr, n_features, f"{what}[{k}]", "the model"))
        else:
            out.append(check_frames(arr, out[0].shape[1] if out else None, f"{what}[{k}]", f"{what}[0]"))
    return out


def check_frames(arr: np.ndarray, n_features: int | None, what: str,
                 reference: str = "the model") -> np.ndarray:
    """Check one float64 sequence, shape (T, D) with T >= 1, D == n_features (if given), all finite."""
    if arr.ndim != 2:
        raise DataError(f"{what}: expected a 2-D array (n_keyframes, n_features), got shape {arr.shape}")
    if arr.shape[0] == 0:
        raise DataError(f"{what}: has 0 keyframes, expected at least 1")
    if n_features is not None and arr.shape[1] != n_features:
        raise DataError(f"{what}: has {arr.shape[1]} features, expected {n_features} (as {reference})")
    if arr.shape[1] == 0:
        raise DataError(f"{what}: has 0 features, expected at least 1")
    if not np.isfinite(arr).all():
        t, d = np.argwhere(~np.isfinite(arr))[0]
        raise DataError(f"{what}: keyframe {t}, feature {d} is {arr[t, d]} (expected a finite number)")
    return arr


def check_prob(p: np.ndarray, name: str, shape: tuple[int, ...], axis: int | None,
               total: bool = True) -> np.ndarray:
    """Check probabilities in [0, 1] of the given shape.

    They must sum to 1 along ``axis`` if ``total``, else not be all 0.
    """
    if p.shape != shape:
        raise DataError(f"{name}: expected shape {shape}, got {p.shape}")
    if not np.isfinite(p).all() or (p < 0).any() or (p > 1 + 1e-12).any():
        raise DataError(f"{name}: entries must be finite probabilities in [0, 1]")
    sums = p.sum(axis=axis)
    if total and not np.allclose(sums, 1.0, rtol=0, atol=1e-8):
        raise DataError(f"{name}: {'rows' if axis else 'entries'} must sum to 1, got {np.round(sums, 10)}")
    if not total and not (sums > 0):
        raise DataError(f"{name}: at least one entry must be positive")
    return p


def check_params(startprob, transmat, endprob, means: np.ndarray, covars: np.ndarray):
    """Validate π, T, ζ (None: no terminal term, ζ = 1), means (N, D), covars (N, D, D).

    Returns (π, T, ζ, has_ζ, μ, Σ) as float64 arrays; raises :class:`DataError`.
    """
    N, D = means.shape
    if not np.isfinite(means).all() or not np.isfinite(covars).all():
        raise DataError("means/covars: contain NaN or infinite values")
    pi = check_prob(np.array(startprob, dtype=np.float64), "startprob", (N,), None)
    T = check_prob(np.array(transmat, dtype=np.float64), "transmat", (N, N), 1)
    if endprob is None:
        zeta, has = np.ones(N), False
    else:
        zeta, has = check_prob(np.array(endprob, dtype=np.float64), "endprob", (N,), None, total=False), True
    asym = np.abs(covars - covars.transpose(0, 2, 1)).max(axis=(1, 2))
    if np.any(asym > 1e-10 * np.abs(covars).max(axis=(1, 2))):
        raise DataError("covars: every covariance matrix must be symmetric")
    return pi, T, zeta, has, means, covars


def check_array_names(arrays: dict, names: tuple[str, ...]) -> None:
    """FormatError unless every one of ``names`` is among a saved model's ``arrays``."""
    missing = [k for k in names if k not in arrays]
    if missing:
        raise FormatError(f"GaussianHMM arrays: missing {missing}, expected {list(names)}")


def check_saved_arrays(arrays: dict, names: tuple[str, ...], n_states: int) -> dict[str, np.ndarray]:
    """A saved model's arrays as float64, their shapes checked against ``n_states`` (FormatError).

    ``means`` (N, D), ``covars`` (N, D, D), ``feature_mean`` / ``feature_scale`` (D,) and finite,
    ``has_endprob`` a 0-d flag; π, T and ζ are checked by :func:`check_params`.
    """
    a = {k: np.array(arrays[k], dtype=np.float64) for k in names}
    means = a["means"]
    if means.ndim != 2 or means.shape[0] != n_states:
        raise FormatError(f"GaussianHMM arrays: means has shape {means.shape}, expected ({n_states}, D)")
    D = means.shape[1]
    for k, shape in (("covars", (n_states, D, D)), ("feature_mean", (D,)), ("feature_scale", (D,)),
                     ("has_endprob", ())):
        if a[k].shape != shape:
            raise FormatError(f"GaussianHMM arrays: {k} has shape {a[k].shape}, expected {shape}")
    if not np.isfinite(a["feature_mean"]).all() or not np.isfinite(a["feature_scale"]).all():
        raise DataError("GaussianHMM arrays: feature_mean/feature_scale contain NaN or infinite values")
    return a
