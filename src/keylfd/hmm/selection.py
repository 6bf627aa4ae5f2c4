"""Number-of-states selection by the Bayesian Information Criterion (Akgun & Thomaz, Sec. 4.5).

N starts at the smallest number of keyframes of any demonstration and grows by
one while BIC keeps decreasing; at every N the best of ``restarts`` randomly
initialised fits (highest log-likelihood) stands for that N.
"""

from __future__ import annotations

import copy
import math
import sys
import time
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from keylfd import tally
from keylfd.errors import DataError
from keylfd.ranges import check_int
from keylfd.hmm._checks import check_sequences
from keylfd.hmm._memo import Memo
from keylfd.hmm.model import GaussianHMM, count_params

_RESERVED = ("n_states", "covariance", "random_state")


@dataclass(frozen=True)
class BicRow:
    """One line of the selection table.

    ``log_likelihood`` is Σ_k log P(X_k) of the best fit at ``n_states`` (original
    units, with terminal term), ``bic = -2 log_likelihood + n_params ln(n_frames)``;
    ``n_failed`` counts restarts that failed numerically; if all failed,
    ``log_likelihood = -inf`` and ``bic = +inf``.
    """

    n_states: int
    log_likelihood: float
    bic: float
    n_failed: int
    n_params: int


class Selection(NamedTuple):
    """Result of :func:`select_bic`; unpacks as ``model, table = select_bic(...)``."""

    model: GaussianHMM
    table: tuple[BicRow, ...]


def _seed_sequence(random_state: object) -> np.random.SeedSequence:
    if isinstance(random_state, np.random.Generator):
        return np.random.SeedSequence(int(random_state.integers(2**63)))
    if random_state is None or (isinstance(random_state, (int, np.integer))
                                and not isinstance(random_state, bool)):
        return np.random.SeedSequence(None if random_state is None else int(random_state))
    raise DataError(f"random_state: expected an int, a numpy Generator or None, got {random_state!r}")


def select_bic(sequences: Sequence[np.ndarray], restarts: int = 10, covariance: str = "full",
               random_state: int | np.random.Generator | None = None, max_states: int | None = None,
               progress: bool = False, **hmm_kwargs: Any) -> Selection:
    """Fit GaussianHMMs of growing size and keep the one with the lowest BIC.

    Parameters
    ----------
    sequences : list of array, shape (T_k, D)
    restarts : int
        Fits per N, each with its own seed (children of ``random_state`` via
        :class:`numpy.random.SeedSequence`; the chosen model's ``random_state`` is
        its seed, so refitting it reproduces it).
    covariance : {"full", "diag"}
    max_states : int or None
        Upper bound on N; N never exceeds the number of distinct keyframes.
    progress : bool
        Print one line per N to stderr.
    **hmm_kwargs
        Further :class:`~keylfd.hmm.GaussianHMM` hyperparameters (reg_covar, n_iter, tol, pseudocount).

    Returns
    -------
    Selection
        ``(model, table)``: the best model and one :class:`BicRow` per N tried,
        in order.  The search stops at the first N whose BIC is not lower than
        the best so far (or at the cap).  A fit that fails numerically
        (LinAlgError, floating-point error, non-finite likelihood) is counted in
        ``n_failed`` and never stops the search; :class:`DataError` only if every
        fit at every N failed.
    """
    seqs = check_sequences(sequences)
    for key in _RESERVED:
        if key in hmm_kwargs:
            raise DataError(f"select_bic: {key!r} is chosen by select_bic, do not pass it in hmm_kwargs")
    check_int(restarts, "restarts", 1)
    if max_states is not None:
        check_int(max_states, "max_states", 1)
    GaussianHMM(1, covariance=covariance, **hmm_kwargs)  # validates the hyperparameters once
    content = tally.content_key(seqs, random_state, {"restarts": int(restarts), "covariance": covariance,
                                                     "max_states": max_states, **hmm_kwargs})
    known = None if progress else _MEMO.get(content)  # progress prints the search: run it
    if known is not None:
        tally.record("select_bic_reused", content)
        return Selection(copy.deepcopy(known.model), known.table)  # the caller may change its model
    t0 = time.perf_counter()
    try:
        found = _search(seqs, restarts, covariance, random_state, max_states, progress, hmm_kwargs)
    finally:
        tally.record("select_bic", content, seconds=time.perf_counter() - t0)
    _MEMO.put(content, Selection(copy.deepcopy(found.model), found.table))
    return found


#: Selections made in this process by content key (sequences, settings, seed): a training set met
#: again with the same settings and seed gets its selection back instead of being refitted (inside
#: :func:`keylfd.tally.remembering` only).
_MEMO = Memo(256, scoped=True)


def _search(seqs: list[np.ndarray], restarts: int, covariance: str, random_state: object,
            max_states: int | None, progress: bool, hmm_kwargs: dict[str, Any]) -> Selection:
    """:func:`select_bic` on checked arguments."""
    ss = _seed_sequence(random_state)
    allx = np.concatenate(seqs)
    n_frames = len(allx)
    cap = len(np.unique(allx, axis=0))
    if max_states is not None:
        cap = min(cap, int(max_states))
    n_states = min(min(len(s) for s in seqs), cap)
    table: list[BicRow] = []
    best: tuple[float, GaussianHMM] | None = None
    while n_states <= cap:
        seeds = [int(c.generate_state(1)[0]) for c in ss.spawn(restarts)]
        top, failed = None, 0
        for seed in seeds:
            model = GaussianHMM(n_states, covariance=covariance, random_state=seed, **hmm_kwargs)
            try:
                with np.errstate(over="raise", invalid="raise", divide="raise", under="ignore"):
                    model._fit_checked(seqs)
            except (ArithmeticError, np.linalg.LinAlgError):
                failed += 1
                continue
            if top is None or model.log_likelihood_ > top.log_likelihood_:
                top = model
        p = count_params(n_states, allx.shape[1], covariance)
        if top is None:
            row = BicRow(n_states, -math.inf, math.inf, failed, p)
        else:
            ll = float(top.log_likelihood_)
            row = BicRow(n_states, ll, float(-2.0 * ll + p * np.log(n_frames)), failed, p)
        table.append(row)
        if progress:
            print(f"select_bic: N={row.n_states} logL={row.log_likelihood:.6g} BIC={row.bic:.6g} "
                  f"params={row.n_params} failed={row.n_failed}/{restarts}", file=sys.stderr)
        if top is not None and (best is None or row.bic < best[0]):
            best = (row.bic, top)
        elif best is not None:
            break
        n_states += 1
    if best is None:
        raise DataError("select_bic: every fit failed numerically "
                        f"for N = {table[0].n_states}..{table[-1].n_states}")
    return Selection(best[1], tuple(table))
