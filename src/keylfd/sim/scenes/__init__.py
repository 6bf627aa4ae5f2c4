"""The task scenes: ``touch`` (practice), ``close_box`` and ``pour`` (the paper's two skills).

``make_scene(name, pose, seed)`` builds one; ``SCENES`` maps the names to their classes.
:mod:`~keylfd.sim.scenes.placements` holds the three placements of every skill, and
:mod:`~keylfd.sim.scenes.teacher_hand` wraps a scene to add the simulated teacher's hand,
upper body and cup (imported explicitly: it is no scene of its own).

Objects of attention and their frames (origin at the centre of the upright
bounding box, z up; see each module):

* ``touch``: the pair of blocks; x from the red (first) block to the blue one.
* ``close_box``: the box, with its lid only while the lid lies over the box
  (hinge angle < 90 deg); x from the hinge to the front.
* ``pour``: the bowl; x along the bowl's own x.  The cup belongs to the hand.

Success is decided from physics only (:meth:`outcome`): contact order
(touch); hinge angle < 5 deg, box tilt < 5 deg and box moved < 3 cm
(close_box); at least 90 % of the beans inside the bowl (pour).
"""

from __future__ import annotations

import numpy as np

from keylfd.errors import InvalidChoiceError
from keylfd.sim.scene import EmptyScene, Scene
from keylfd.sim.scenes.close_box import CloseBoxScene
from keylfd.sim.scenes.placements import POSES
from keylfd.sim.scenes.pour import PourScene
from keylfd.sim.scenes.touch import TouchScene

SCENES: dict[str, type] = {"touch": TouchScene, "close_box": CloseBoxScene, "pour": PourScene}
#: Valid pose numbers of every skill.
POSE_NUMBERS = (1, 2, 3)


def make_scene(name: str, pose: int = 1, seed: int | None = None, **options) -> Scene:
    """A scene by skill name.

    Parameters
    ----------
    name : {"touch", "close_box", "pour", "empty"}
    pose : int
        Object pose 1, 2 or 3 (the paper's Fig. 6); ignored for ``"empty"``.
    seed : int or None
        Seed of the pose jitter; None lets the World's generator jitter the pose.
    **options
        Passed to the scene class (e.g. ``jitter=False``, ``n_beans=`` for pour; ``closed=True`` for
        close_box / ``filled=True`` for pour start the scene already in its goal state).
    """
    if name == "empty":
        return EmptyScene()
    if name not in SCENES:
        raise InvalidChoiceError("scene", name, [*SCENES, "empty"])
    valid = range(1, len(POSES[name]) + 1)
    if isinstance(pose, bool) or not isinstance(pose, (int, np.integer)) or int(pose) not in valid:
        raise InvalidChoiceError(f"pose of {name}", pose, valid)
    return SCENES[name](int(pose), seed=seed, **options)


__all__ = ["SCENES", "POSE_NUMBERS", "CloseBoxScene", "PourScene", "TouchScene", "make_scene"]
