"""What users of a fitted HMM read of it, as structural types (a fitted GaussianHMM is each)."""

from __future__ import annotations

from typing import Protocol

import numpy as np


class MarkovChain(Protocol):
    """The chain: prior π (N,), transitions T (N, N), rows the from-state, terminal weights ζ (N,) or None."""

    @property
    def startprob_(self) -> np.ndarray: ...
    @property
    def transmat_(self) -> np.ndarray: ...
    @property
    def endprob_(self) -> np.ndarray | None: ...
