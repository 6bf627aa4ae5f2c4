"""Step 3 of the study: robot trials of each teacher's learned skill (paper Sec. 6.2-6.3, Table 3).

- :mod:`~keylfd.study.trials.trial`: one execution in a fresh world, judged by physics, and one
  teacher's batch of trials with every study planner;
- :mod:`~keylfd.study.trials.monitoring`: execution success and goal-monitoring statistics, and the
  failure-cause counts;
- :mod:`~keylfd.study.trials.causes`: why one execution failed (from physics and from the plan);
- :mod:`~keylfd.study.trials.planner_results`: every planner's success and causes into the results;
- :mod:`~keylfd.study.trials.benchmark`: the monitoring benchmark (every goal model on the same
  executions);
- :mod:`~keylfd.study.trials.overlays`: the learned states over the robot's camera image (a report figure).
"""
