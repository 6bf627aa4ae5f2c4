"""Step 4 of the study (``keylfd study --improve``): beyond the paper, on the same teachers and scenes.

- :mod:`~keylfd.study.beyond.experiments`: the settings and the runner of the four experiments, in order:
- :mod:`~keylfd.study.beyond.online`: online monitoring with early stop (the goal judge's progress
  thresholds on its running course score, :mod:`keylfd.monitoring.judge`);
- :mod:`~keylfd.study.beyond.retry`: retry with another plan when the robot's own goal judge says
  "failed" (:mod:`~keylfd.study.beyond.retry_first`: a retry's first try taken from the Table-3 execution);
- :mod:`~keylfd.study.beyond.improve`: self-improvement with the goal judge as the objective, run as
  an experiment (learn, improve, audit, evaluate) by :mod:`~keylfd.study.beyond.improve_trials`;
- :mod:`~keylfd.study.beyond.precondition_trials`: does the learned pre-condition check
  (:mod:`keylfd.monitoring.precondition`) tell executable scenes from ones that are not?
"""
