"""Step 2 of the study: cross-validation of the learned models (paper Sec. 6.1, Tables 2a/2b).

- :mod:`~keylfd.study.crossval.thresholds`: the paper's fixed log tau and the calibrated one;
- :mod:`~keylfd.study.crossval.folds`: what one fold trains and tests on, run in parallel;
- :mod:`~keylfd.study.crossval.analysis`: the analyses over folds (1vs7, 7vs1, aggregate) and each
  teacher's calibration for the trials.

Works on demonstrations only: nothing here imports the simulator.
"""
