"""Front ends of a teaching session on the simulator: where the teacher's hands and eyes are simulated.

:mod:`.simulation` makes the simulated World of a skill, resets it, turns close_box's lid and lists
and moves the scene's movable bodies and hinges: the one module of :mod:`keylfd.teach` that imports
:mod:`keylfd.sim` or MuJoCo.  :mod:`.terminal` is the typed / scripted front end (``keylfd teach``);
the browser front end is :mod:`keylfd.teach.web`.  Importing this package imports neither.
"""
