"""The goal model judging an execution.

:mod:`.monitor` ``Verdict``, ``monitor`` and the online ``Monitor`` / ``EarlyMonitor``;
:mod:`.progress` progress-dependent thresholds from held-out running scores (early stop);
:mod:`.precondition` whether a scene is one the skill starts from.
"""
