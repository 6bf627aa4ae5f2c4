"""How many HMM fits this process ran, and how many of them repeated a fit it had already made.

Every :func:`keylfd.hmm.select_bic` call, every single Baum-Welch fit (one restart at one N),
every ridge search (:func:`keylfd.ridge.choose_ridge`) and every goal-judge fit
(:meth:`keylfd.monitoring.judge.GoalJudge.fit`; its selection and held-out refits are counted as
such too) is recorded under a *kind*.  A selection, a ridge search or a judge is also recorded
under a content key (:func:`content_key`: the bytes of its sequences, every setting and its seed),
so that two calls with the same key are the same computation done twice: a measurement of waste,
used by the study's phase profile (``timings.json``).  A call with no reproducible seed
(``random_state=None`` or a Generator) has no key and never counts as a repeat.

The counts are per process; so is :func:`remembering`, the switch under which the content-keyed
memos of selections, ridge choices and judges answer (:mod:`keylfd.hmm._memo`, :mod:`keylfd.ridge`).
This module imports only numpy, so that a study's worker can count without loading the HMM code.

The counts are per process.  :func:`isolated` runs a piece of work against a fresh tally and
returns it, so that a worker process can send its counts back with its result and the caller
:func:`merge` them into its own (:func:`keylfd.study.parallel.map_tasks` does this); in-process
the counts then land where they would have anyway.
"""

from __future__ import annotations

import hashlib
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: The kinds recorded: BIC selections run and those whose result this process knew already
#: (:func:`keylfd.hmm.select_bic`), single Baum-Welch fits, ridge searches run and known already
#: (:func:`keylfd.ridge.choose_ridge`), goal judges fitted and known already (``GoalJudge.fit``).
KINDS: tuple[str, ...] = ("select_bic", "select_bic_reused", "baum_welch", "choose_ridge",
                          "choose_ridge_reused", "goal_judge", "goal_judge_reused")


@dataclass(frozen=True)
class Tally:
    """Counts per kind, and per kind the calls per content key.

    Frozen as a whole; its two counters are the accumulators :func:`record` adds to (a tally
    is replaced, never reassigned, by :func:`isolated`).
    """

    calls: Counter = field(default_factory=Counter)
    keys: dict[str, Counter] = field(default_factory=dict)
    #: Seconds of wall time spent inside the calls of each timed kind (summed over processes).
    seconds: dict[str, float] = field(default_factory=dict)

    def copy(self) -> Tally:
        keys = {k: Counter(v) for k, v in self.keys.items()}
        return Tally(Counter(self.calls), keys, dict(self.seconds))

    def add(self, other: Tally) -> None:
        """Add ``other``'s counts to these."""
        self.calls.update(other.calls)
        for kind, s in other.seconds.items():
            self.seconds[kind] = self.seconds.get(kind, 0.0) + s
        for kind, counter in other.keys.items():
            self.keys.setdefault(kind, Counter()).update(counter)

    def since(self, before: Tally) -> Tally:
        """What was recorded after ``before`` (a :meth:`copy` of this tally taken earlier)."""
        keys = {kind: counter - before.keys.get(kind, Counter()) for kind, counter in self.keys.items()}
        seconds = {k: v - before.seconds.get(k, 0.0) for k, v in self.seconds.items()}
        return Tally(self.calls - before.calls, {k: v for k, v in keys.items() if v}, seconds)

    def summary(self, earlier: Tally | None = None) -> dict[str, dict[str, float]]:
        """Per kind: ``calls``; for keyed kinds also ``distinct`` keys, ``repeated`` (calls that
        repeated a key of this tally: ``keyed - distinct``) and, given ``earlier`` (what ran before),
        ``already_done`` (calls whose key ``earlier`` had already computed) and ``redundant`` (calls
        that repeated a computation made before, in ``earlier`` or in this tally); for timed kinds
        ``seconds`` (inside the calls, summed over processes; a ridge search's selections are
        counted in both)."""
        out: dict[str, dict[str, float]] = {}
        for kind in KINDS:
            entry: dict[str, float] = {"calls": int(self.calls.get(kind, 0))}
            if kind in self.seconds:  # a kind never called has no entry
                entry["seconds"] = round(float(self.seconds[kind]), 3)
            counter = self.keys.get(kind)
            if kind != "baum_welch":
                counter = counter or Counter()
                entry["keyed"] = int(sum(counter.values()))
                entry["distinct"] = len(counter)
                entry["repeated"] = entry["keyed"] - entry["distinct"]
                if earlier is not None:
                    seen = earlier.keys.get(kind, Counter())
                    entry["already_done"] = int(sum(c for k, c in counter.items() if k in seen))
                    # every call but the first of each computation new to the run
                    entry["redundant"] = entry["keyed"] - sum(1 for k in counter if k not in seen)
            out[kind] = entry
        for name in sorted(set(self.seconds) - set(KINDS)):  # other timed work, e.g. a study's tasks
            out[name] = {"seconds": round(float(self.seconds[name]), 3)}
        return out


_current = Tally()
_remembering = 0


@contextmanager
def remembering() -> Iterator[None]:
    """Let the content-keyed memos answer for the duration of the block (nestable).

    Outside it :func:`keylfd.hmm.select_bic` and :func:`keylfd.ridge.choose_ridge` always compute
    (a test that replaces a fit to make it fail sees it fail); the study runs every task inside it.
    """
    global _remembering
    _remembering += 1
    try:
        yield
    finally:
        _remembering -= 1


def remembering_now() -> bool:
    """Whether the memos answer now (inside :func:`remembering`)."""
    return _remembering > 0


def current() -> Tally:
    """This process's tally (of the innermost :func:`isolated` block, if any)."""
    return _current


def record(kind: str, key: str | None = None, n: int = 1, seconds: float | None = None) -> None:
    """Count ``n`` calls of ``kind``, under content key ``key`` if it has one, taking ``seconds``."""
    _current.calls[kind] += n
    if seconds is not None:
        _current.seconds[kind] = _current.seconds.get(kind, 0.0) + seconds
    if key is not None:
        _current.keys.setdefault(kind, Counter())[key] += n


def merge(other: Tally) -> None:
    """Add a tally made elsewhere (e.g. in a worker process) to this process's."""
    _current.add(other)


@contextmanager
def isolated() -> Iterator[Tally]:
    """Record into a fresh tally for the duration of the block; yields it.

    The tally is *not* added back to the enclosing one: the caller merges it where it
    belongs (so that work done in-process and work done in a worker are counted once).
    """
    global _current
    outer, _current = _current, Tally()
    try:
        yield _current
    finally:
        _current = outer


def content_key(sequences: Sequence[np.ndarray], seed: object, settings: Mapping[str, Any]) -> str | None:
    """SHA-256 of the sequences' shapes and float64 bytes, the seed and every setting; None without
    a reproducible seed (an int)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
        return None
    h = hashlib.sha256()
    for s in sequences:
        a = np.ascontiguousarray(s, dtype=np.float64)
        h.update(repr(a.shape).encode())
        h.update(a.tobytes())
    h.update(repr((int(seed), sorted((str(k), repr(v)) for k, v in settings.items()))).encode())
    return h.hexdigest()[:32]
