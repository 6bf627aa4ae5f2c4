"""MuJoCo simulation of the paper's workplace: a 7-DOF arm beside a table, an overhead RGB-D camera.

Needs the ``sim`` extra (mujoco, mink, daqp).  Entry point: :class:`keylfd.sim.world.World`,
which implements :class:`keylfd.robot.Robot` and :class:`keylfd.robot.Camera`; the rest of keylfd
uses it through those protocols.  Submodules are imported explicitly
(``from keylfd.sim.world import World``) so that ``import keylfd.sim`` stays cheap.

In the order a World is built and run:

* ``layout``, ``workplace``, ``arm`` (``assets/arm.xml``): where things stand, the fixed room, the arm;
* ``scene`` and ``scenes/``: the contract with the task scenes, the scenes (touch, close_box, pour),
  their placements, and the teacher's body added to a scene (``scenes/teacher_hand``);
* ``handle``: what the World's parts see of it (model, data, arm ids, one control tick);
* ``ik``, ``plans``, ``control``: IK, the motions the arm is to track, the tracking servo loop;
* ``camera``: the overhead RGB-D camera and its noise;
* ``world``: the World that puts them together;
* ``expert``, ``still``, ``perf``: the scripted experts, waiting until the scene is at rest, speed figures.

See ``README_DEV.md`` (next to this file) for the developer's guide.
"""
