"""Step 4 of the study (``keylfd study --improve``): beyond the paper, on the same teachers and scenes.

- :mod:`~keylfd.study.beyond.experiments`: the settings and the runner of the four experiments;
- :mod:`~keylfd.study.beyond.online`: online early stop and retry with another plan
  (:mod:`~keylfd.study.beyond.retry_first`: a retry's first try from the Table-3 execution);
- :mod:`~keylfd.study.beyond.improve`: self-improvement with the goal model as the objective;
- :mod:`~keylfd.study.beyond.precondition_trials`: does the learned pre-condition check
  (:mod:`keylfd.precondition`) tell executable scenes from ones that are not?
"""
