"""What a simulated teacher sees of the result of their own demonstration, and when they look.

A person says "end here" when the result is there to see, so before the last
keyframe the teacher waits (simulated time, hands still) until the scene has
come to rest (:func:`keylfd.sim.still.wait_until_still`, at most
``LOOK_SECONDS``).  Then they look, as an observer would, at where things are
-- never at the scene's success predicate -- and a teacher who sees their own
kinesthetic demonstration fail does it again (at most ``MAX_REDOS`` times, as a
person would; the failed one is abandoned with the reason they saw).

What a person notices is coarser than the physics predicate (90 % of the beans
in the bowl, lid under 5 deg, box moved under 3 cm and tilted under 5 deg):

* pour: a handful of beans outside the bowl -- more than ``SPILL_NOTICED`` of
  them on the table or still in the cup;
* close_box: the lid visibly not down (above ``LID_NOTICED_DEG``), the box
  pushed away (farther than ``SHIFT_NOTICED`` from where it stood when they
  began) or tipped (more than ``TILT_NOTICED_DEG``);
* touch: a block pushed off its place (farther than ``SHIFT_NOTICED``) or a
  block not touched (the person felt whether the fingers reached it).

So a few demonstrations the predicate calls failed are kept: what the
teachers' goal models learn from is what people accept, not what the physics
checks.  Thresholds are a person's eye, set once for every teacher.
"""

from __future__ import annotations

import numpy as np

from keylfd.sim.scene import tilt_deg
from keylfd.sim.still import wait_until_still

#: At most this long (s of simulated time) does a teacher wait for the scene to come to rest.
LOOK_SECONDS = 2.0
#: Redos of one kinesthetic demonstration a teacher will do before keeping what they got: one (a person who
#: sees the same thing go wrong twice keeps it and moves on; it also bounds the study's extra work).
MAX_REDOS = 1
#: Fraction of the beans outside the bowl that a person notices (7 of 48).
SPILL_NOTICED = 0.15
LID_NOTICED_DEG = 12.0
SHIFT_NOTICED = 0.05
TILT_NOTICED_DEG = 10.0


def wait_for_result(world) -> float:
    """The teacher waits, hands still, until the scene has come to rest; returns the seconds waited."""
    return wait_until_still(world, LOOK_SECONDS)


class Glance:
    """What a teacher remembers of the scene at the start and sees at the end of a demonstration.

    Parameters
    ----------
    world : keylfd.sim.world.World
        The demonstration's world, before the teacher starts.
    """

    def __init__(self, world):
        self.skill = world.scene.name
        self.start = self._where(world)

    def _where(self, world) -> np.ndarray:
        scene = world.scene
        if self.skill == "close_box":
            return scene.box_pose(world)[None, :]
        if self.skill == "touch":
            return np.array([world.data.xpos[b] for b in _block_bodies(world)])
        return np.zeros((0, 3))

    def failure(self, world) -> str | None:
        """What the teacher sees gone wrong now (None: it looks done)."""
        scene = world.scene
        if self.skill == "pour":
            n = scene.n_beans
            outside = n - int(scene.beans_in_bowl(world).sum())
            if outside > SPILL_NOTICED * n:
                in_cup = int(scene.beans_in_cup(world).sum())
                return f"{outside} of {n} beans not in the bowl ({in_cup} still in the cup)"
            return None
        if self.skill == "close_box":
            lid = float(scene.lid_angle_deg(world))
            box = scene.box_pose(world)
            shift = float(np.linalg.norm(box[:2] - self.start[0, :2]))
            tilt = float(tilt_deg(box[3:]))
            seen = [f"lid still open ({lid:.0f} deg)"] if lid > LID_NOTICED_DEG else []
            seen += [f"box pushed {100 * shift:.0f} cm"] if shift > SHIFT_NOTICED else []
            seen += [f"box tipped {tilt:.0f} deg"] if tilt > TILT_NOTICED_DEG else []
            return "; ".join(seen) or None
        if self.skill == "touch":
            now = np.array([world.data.xpos[b] for b in _block_bodies(world)])
            moved = float(np.max(np.linalg.norm(now - self.start, axis=1)))
            if moved > SHIFT_NOTICED:
                return f"a block pushed {100 * moved:.0f} cm"
            if len(set(scene.touched_)) < 2:
                return "did not touch both blocks"
            return None
        return None


def _block_bodies(world) -> list[int]:
    import mujoco

    return [mujoco.mj_name2id(world.model, mujoco.mjtObj.mjOBJ_BODY, f"block{i}") for i in range(2)]
