"""Gaussian hidden Markov models of keyframe sequences, and the choice of their number of states.

:mod:`.model` the :class:`GaussianHMM` (prior, transitions, terminal probabilities, Gaussian
emissions); :mod:`.selection` :func:`select_bic`, the number of states by BIC (Sec. 4.5);
:mod:`.protocols` what planning and monitoring read of a fitted model.
The private modules are the numerics behind them: ``_em`` (forward-backward, Baum-Welch,
Viterbi in log space), ``_init`` (k-means initialisation), ``_cache`` (Cholesky factors of
the emissions), ``_checks`` (argument validation).
"""

from keylfd.hmm._checks import check_sequences
from keylfd.hmm.model import COVARIANCES, GaussianHMM, count_params
from keylfd.hmm.protocols import MarkovChain
from keylfd.hmm.selection import BicRow, Selection, select_bic

__all__ = ["COVARIANCES", "BicRow", "GaussianHMM", "MarkovChain", "Selection", "check_sequences",
           "count_params", "select_bic"]
