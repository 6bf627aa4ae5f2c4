"""A bounded, process-local memo of pure computations, keyed by the content of their inputs.

Used where the same computation recurs: a BIC selection on a training set that an earlier
selection already fitted with the same settings and seed (the inner folds of two ridge searches
over overlapping demonstrations coincide), and a k-means run the ridge search repeats for every
ridge of its grid (the ridge enters only after k-means).  Both are deterministic functions of
what the key hashes, so a hit returns what the computation would have returned.  The memo lives
in one process and forgets the least recently used entries beyond its size.

A *scoped* memo answers only inside :func:`keylfd.tally.remembering` (the study runs each of its tasks so,
:func:`keylfd.study.parallel.map_tasks`): a direct call of :func:`keylfd.hmm.select_bic` -- say, a
test that replaces a fit to make it fail -- always computes.
"""

from __future__ import annotations

from collections import OrderedDict
from typing import Any

from keylfd.tally import remembering_now

class Memo:
    """``get`` / ``put`` by key, at most ``size`` entries (least recently used dropped first).

    ``scoped``: ``get`` answers only inside :func:`keylfd.tally.remembering` (``put`` always stores).
    """

    def __init__(self, size: int, scoped: bool = False):
        self.size = int(size)
        self.scoped = bool(scoped)
        self._entries: OrderedDict[str, Any] = OrderedDict()

    def get(self, key: str | None) -> Any:
        """The value stored under ``key``, or None (always None for key None, or out of scope)."""
        if key is None or key not in self._entries or (self.scoped and not remembering_now()):
            return None
        self._entries.move_to_end(key)
        return self._entries[key]

    def put(self, key: str | None, value: Any) -> None:
        if key is None:
            return
        self._entries[key] = value
        self._entries.move_to_end(key)
        while len(self._entries) > self.size:
            self._entries.popitem(last=False)

    def clear(self) -> None:
        self._entries.clear()
