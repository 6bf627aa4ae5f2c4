"""Waiting until the scene has come to rest: what a person does before looking at the result.

A person says "end here" when the result is there to see -- the beans have
landed (in the bowl or on the table), the lid has dropped and rests on the
box -- and the robot looks at its last keyframe the same way.  Both wait in
simulated time while the arm (and the teacher's hand) hold still, until
nothing falls, bounces or swings any more: every free body's vertical speed is
below ``STILL_SPEED`` and its horizontal speed below ``ROLL_SPEED``, and every
hinge or slide joint turns slower than ``STILL_TURN``, at two checks in a row
``CHECK_SECONDS`` apart (a bean at the top of a bounce is momentarily slow), or
until a time cap.  The beans are spheres without rolling friction: once down
they may roll on across the bowl's bottom for a long time at a few cm/s, which a
person watching counts as landed.

Only joints outside the robot count (the arm is held by its servos, mocap
bodies such as a teacher's hand have no joints).  This reads velocities, never
the scene's success predicate.
"""

from __future__ import annotations

import mujoco
import numpy as np

#: Free bodies moving up or down slower than this are down (m/s): a bean creeping a centimetre in a second.
STILL_SPEED = 0.01
#: ... and rolling or sliding slower than this (m/s): a bean rolling slowly on the bowl's bottom has landed.
ROLL_SPEED = 0.1
#: Hinges and slides slower than this are at rest (rad/s or m/s): a lid turning 3 degrees in a second.
STILL_TURN = 0.05
#: Time between two looks at the scene (s).
CHECK_SECONDS = 0.05


def loose_dofs(world) -> tuple[np.ndarray, np.ndarray]:
    """Degrees of freedom of the scene's loose bodies: (free-body linear dofs (n, 3), hinge/slide dofs (m,)).

    A joint is the robot's when its body hangs from the same root body as the robot's geoms.
    """
    m = world.model
    robot_roots = set(int(r) for r in m.body_rootid[m.geom_bodyid[world.robot_geoms]])
    lin, turn = [], []
    for j in range(m.njnt):
        if int(m.body_rootid[m.jnt_bodyid[j]]) in robot_roots:
            continue
        adr, kind = int(m.jnt_dofadr[j]), int(m.jnt_type[j])
        if kind == mujoco.mjtJoint.mjJNT_FREE:
            lin.append(np.arange(adr, adr + 3))
        elif kind in (mujoco.mjtJoint.mjJNT_HINGE, mujoco.mjtJoint.mjJNT_SLIDE):
            turn.append(adr)
    return (np.array(lin, dtype=int).reshape(-1, 3), np.array(turn, dtype=int))


def is_still(world, dofs: tuple[np.ndarray, np.ndarray] | None = None) -> bool:
    """True when no loose body of the scene moves faster than the thresholds now."""
    lin, turn = loose_dofs(world) if dofs is None else dofs
    qvel = world.data.qvel
    if len(lin):
        v = qvel[lin]
        if float(np.max(np.abs(v[:, 2]))) >= STILL_SPEED:
            return False
        if float(np.max(np.hypot(v[:, 0], v[:, 1]))) >= ROLL_SPEED:
            return False
    return not (len(turn) and float(np.max(np.abs(qvel[turn]))) >= STILL_TURN)


def wait_until_still(world, max_seconds: float) -> float:
    """Hold everything where it is until the scene is at rest (two still looks in a row) or ``max_seconds``.

    Returns the simulated seconds waited.  The arm holds its servo set-points
    (``World.advance``); mocap bodies (a teacher's hand or cup) stay put.
    """
    dofs = loose_dofs(world)
    t0 = world.time
    still_looks = 1 if is_still(world, dofs) else 0
    while still_looks < 2 and world.time - t0 < max_seconds - 1e-9:
        world.advance(CHECK_SECONDS)
        still_looks = still_looks + 1 if is_still(world, dofs) else 0
    return float(world.time - t0)
