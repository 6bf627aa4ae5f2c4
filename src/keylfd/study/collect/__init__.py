"""Step 1 of the study: simulated naive teachers and their teaching sessions (paper Sec. 5.2).

- :mod:`~keylfd.study.collect.teachers`: seeded teacher profiles with their own habits, and their paths;
- :mod:`~keylfd.study.collect.protocol`: one teacher's session (practice, counterbalanced skills,
  kinesthetic then goal-only demonstrations, redos of what they saw fail);
- :mod:`~keylfd.study.collect.goal_only`: goal-only demonstrations, the teacher's own hand in view;
- :mod:`~keylfd.study.collect.watching`: when a teacher (and later the robot) looks at a result;
- :mod:`~keylfd.study.collect.tracking`: the perceiver that turns a camera cloud into keyframes,
  used for the demonstrations here and for the robot's trials.
"""
