"""MuJoCo simulation of the paper's workplace: a 7-DOF arm beside a table, an overhead RGB-D camera.

Needs the ``sim`` extra (mujoco, mink, daqp).  Entry point: :class:`keylfd.sim.world.World`,
which implements :class:`keylfd.robot.Robot` and :class:`keylfd.robot.Camera`.  Submodules are
imported explicitly (``from keylfd.sim.world import World``) so that ``import keylfd.sim`` stays cheap.
"""
