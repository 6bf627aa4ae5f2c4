"""keylfd.hmm against hmmlearn 0.3.3 on data shaped like the paper's (run by hand).

    .venv/bin/python benchmarks/bench_hmm.py [--repeats 3]

Data: 9 demonstrations of 4–6 keyframes from a 4-state left-to-right process
with noise, in 43-D (goal space) and 7-D (action space), generated
deterministically.  For each dimension, in the same process on the same data:

* BIC selection: ``keylfd.hmm.select_bic`` (10 restarts per N) against the same
  procedure written with ``hmmlearn.hmm.GaussianHMM(covariance_type="full")``
  with its default initialisation (k-means, n_init=10) and the same n_iter, the
  same seeds, the same N search (start at the shortest demonstration, grow
  while BIC decreases, cap at the number of distinct keyframes) and the same
  parameter count (without ζ on the hmmlearn side, which has none).
* score of a 6-keyframe sequence: our model against an hmmlearn model holding
  the same π, T, μ, Σ (our score includes ζ; hmmlearn's cannot).

Both sides run with BLAS/OpenMP limited to one thread (keylfd does this itself
inside fit): on tens of keyframes threads only add start-up and contention.
An hmmlearn fit that raises or yields a non-finite likelihood is a failure;
its logged warnings are counted by kind.
"""

from __future__ import annotations

import argparse
import logging
import statistics
import time
import warnings
from collections import Counter

import numpy as np
from threadpoolctl import threadpool_limits

from keylfd.hmm import GaussianHMM, count_params, select_bic

N_ITER = 100
RESTARTS = 10


def paper_like(dim: int, seed: int = 7, n_seq: int = 9) -> list[np.ndarray]:
    """Deterministic 4-state left-to-right demonstrations of 4–6 keyframes each."""
    rng = np.random.default_rng(seed)
    means = rng.normal(size=(4, dim)) * 2.0
    seqs = []
    for k in range(n_seq):
        length = 4 + k % 3
        states = np.sort(np.concatenate([np.arange(4), rng.integers(0, 4, size=length - 4)]))
        seqs.append(means[states] + 0.15 * rng.normal(size=(length, dim)))
    return seqs


class _CountLog(logging.Handler):
    def __init__(self) -> None:
        super().__init__()
        self.kinds: Counter[str] = Counter()

    def emit(self, record: logging.LogRecord) -> None:
        self.kinds[record.getMessage().split(".")[0][:60]] += 1


def hmmlearn_select(seqs: list[np.ndarray], restarts: int, random_state: int):
    """The select_bic procedure with hmmlearn's GaussianHMM; returns (model, table, failures, warnings)."""
    from hmmlearn import hmm

    X = np.concatenate(seqs)
    lengths = [len(s) for s in seqs]
    ss = np.random.SeedSequence(random_state)
    cap = len(np.unique(X, axis=0))
    n_states = min(min(lengths), cap)
    best, table, failures = None, [], 0
    counter = _CountLog()
    logger = logging.getLogger("hmmlearn")
    logger.addHandler(counter)
    logger.propagate = False
    try:
        while n_states <= cap:
            top, top_ll = None, -np.inf
            for seed in [int(c.generate_state(1)[0]) for c in ss.spawn(restarts)]:
                model = hmm.GaussianHMM(n_states, covariance_type="full", n_iter=N_ITER, random_state=seed)
                try:
                    with warnings.catch_warnings(record=True) as caught, np.errstate(all="ignore"):
                        warnings.simplefilter("always")
                        model.fit(X, lengths)
                        ll = model.score(X, lengths)
                    for w in caught:
                        counter.kinds[str(w.message)[:60]] += 1
                except Exception as exc:  # any hmmlearn error is a failed fit here
                    counter.kinds[f"{type(exc).__name__}: {str(exc)[:40]}"] += 1
                    failures += 1
                    continue
                if not np.isfinite(ll):
                    failures += 1
                    continue
                if ll > top_ll:
                    top, top_ll = model, ll
            p = count_params(n_states, X.shape[1], "full", has_endprob=False)
            bic = -2 * top_ll + p * np.log(len(X)) if top is not None else np.inf
            table.append((n_states, top_ll, bic))
            if top is not None and (best is None or bic < best[0]):
                best = (bic, top)
            elif best is not None:
                break
            n_states += 1
    finally:
        logger.removeHandler(counter)
        logger.propagate = True
    return (best[1] if best else None), table, failures, counter.kinds


def paired_times(fa, fb, reps_a: int, reps_b: int, blocks: int = 21) -> tuple[float, float, float]:
    """Alternate blocks of calls of fa and fb; (median s/call of fa, of fb, median of per-pair ratios b/a).

    Pairing adjacent blocks keeps the ratio meaningful on a machine whose load changes.
    """
    fa(), fb()
    ta, tb = [], []
    for _ in range(blocks):
        t0 = time.perf_counter()
        for _ in range(reps_a):
            fa()
        t1 = time.perf_counter()
        for _ in range(reps_b):
            fb()
        t2 = time.perf_counter()
        ta.append((t1 - t0) / reps_a)
        tb.append((t2 - t1) / reps_b)
    return statistics.median(ta), statistics.median(tb), statistics.median(b / a for a, b in zip(ta, tb))


def run(dim: int, repeats: int) -> None:
    from hmmlearn import hmm

    seqs = paper_like(dim)
    ours, theirs = [], []
    our_failed = h_failed = our_fits = h_fits = 0
    for r in range(repeats):  # interleaved so that machine load hits both sides alike
        t0 = time.perf_counter()
        model, table = select_bic(seqs, restarts=RESTARTS, random_state=r, n_iter=N_ITER)
        ours.append(time.perf_counter() - t0)
        t0 = time.perf_counter()
        h_model, h_table, failed, h_warn = hmmlearn_select(seqs, RESTARTS, r)
        theirs.append(time.perf_counter() - t0)
        our_failed += sum(row.n_failed for row in table)
        h_failed += failed
        our_fits += RESTARTS * len(table)
        h_fits += RESTARTS * len(h_table)
    print(f"\n== {dim}-D: {len(seqs)} sequences of {sorted({len(s) for s in seqs})} keyframes, "
          f"{RESTARTS} restarts per N, n_iter={N_ITER}")
    print("keylfd   table: " + ", ".join(f"N={row.n_states} BIC={row.bic:.1f}" for row in table)
          + f" -> N={model.n_states} (last run); failed fits {our_failed} of {our_fits} (all runs)")
    print("hmmlearn table: " + ", ".join(f"N={n} BIC={b:.1f}" for n, _, b in h_table)
          + f" -> N={h_model.n_components if h_model else None} (last run); "
          f"failed fits {h_failed} of {h_fits}")
    print(f"hmmlearn warnings/errors (last run): {dict(h_warn) or 'none'}")
    t_ours, t_theirs = statistics.median(ours), statistics.median(theirs)
    ratio = statistics.median(b / a for a, b in zip(ours, theirs))
    per_ours, per_theirs = sum(ours) / our_fits, sum(theirs) / h_fits
    print(f"select_bic: keylfd {t_ours * 1e3:.1f} ms, hmmlearn {t_theirs * 1e3:.1f} ms "
          f"(medians of {repeats} interleaved runs) -> ratio {ratio:.1f}x")
    print(f"  per fit: keylfd {per_ours * 1e3:.2f} ms, hmmlearn {per_theirs * 1e3:.2f} ms "
          f"-> ratio {per_theirs / per_ours:.1f}x (hmmlearn's N search may go further)")

    X = seqs[-1]
    assert len(X) == 6
    twin = hmm.GaussianHMM(model.n_states, covariance_type="full", init_params="", params="")
    twin.n_features = dim
    twin.startprob_, twin.transmat_ = model.startprob_.copy(), model.transmat_.copy()
    twin.means_, twin.covars_ = model.means_.copy(), model.covars_.copy()
    plain = GaussianHMM.from_params(model.startprob_, model.transmat_, None, model.means_, model.covars_)
    gap = abs(plain.score(X) - twin.score(X))
    s_ours, s_theirs, s_ratio = paired_times(lambda: model.score(X), lambda: twin.score(X), 500, 50)
    print(f"score (6 keyframes, N={model.n_states}): keylfd {s_ours * 1e6:.1f} us, "
          f"hmmlearn {s_theirs * 1e6:.1f} us -> ratio {s_ratio:.1f}x  "
          f"(same parameters; |keylfd without zeta - hmmlearn| = {gap:.2e})")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="selections per side (median reported)")
    args = parser.parse_args()
    with threadpool_limits(limits=1):
        for dim in (43, 7):
            run(dim, args.repeats)


if __name__ == "__main__":
    main()
