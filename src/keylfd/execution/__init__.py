"""From a learned action model to a motion of the robot.

:mod:`.poses` pose conventions (x, y, z, qw, qx, qy, qz) and frames; :mod:`.action` the
paper's Algorithm 1 (state paths) and the trajectory through a path's states;
:mod:`.planning` the planners (``alg1``, ``coverage``, ``viterbi``, ``medoid``, ``split``, ``demo``,
``demo_means``) and retry plans; :mod:`.keyframes` demonstrated plan keyframes (state medoids and clusters);
:mod:`.trajectory` acceleration-bounded splines and their CSV files; :mod:`.limits` the arm's
motion limits every trajectory is checked against.
"""
