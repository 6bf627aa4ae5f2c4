"""The three initial object poses of every skill (the paper's Fig. 6), with seeded jitter.

A pose is a table-plane placement: the (x, y) of the object's reference point in
the robot frame and its yaw about +z.  Pose numbers are 1-based as on the
command line.  The jitter of every pose is uniform in +-``JITTER_XY`` metres and
+-``JITTER_YAW_DEG`` degrees, drawn from the scene's random generator.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from keylfd.errors import InvalidChoiceError
from keylfd.sim.layout import OBJECT_CENTRE_XY

#: Half-width of the uniform position jitter (m) and yaw jitter (degrees).
JITTER_XY = 0.02
JITTER_YAW_DEG = 4.0


@dataclass(frozen=True)
class TablePlacement:
    """Where an object stands: reference point ``xy`` (m, robot frame) and ``yaw`` (radians about +z)."""

    label: str
    xy: tuple[float, float]
    yaw: float

    def jittered(self, rng: np.random.Generator | None) -> TablePlacement:
        """This placement moved by the seeded jitter (unchanged for ``rng=None``)."""
        if rng is None:
            return self
        dx, dy = rng.uniform(-JITTER_XY, JITTER_XY, size=2)
        dyaw = np.radians(rng.uniform(-JITTER_YAW_DEG, JITTER_YAW_DEG))
        return TablePlacement(self.label, (self.xy[0] + dx, self.xy[1] + dy), self.yaw + dyaw)


_C = (float(OBJECT_CENTRE_XY[0]), float(OBJECT_CENTRE_XY[1]))

#: Per skill, the three placements.  Box yaw is the direction from the hinge to the
#: front edge: 0 = hinge on the robot's side ("horizontal"; the box stands a little
#: further out and to the right, where the arm can reach under the lid without
#: passing the wrist near its own base), 90 deg = hinge on the robot's right
#: ("vertical"), 45 deg in between ("rotated").
POSES: dict[str, tuple[TablePlacement, TablePlacement, TablePlacement]] = {
    "touch": (
        TablePlacement("side by side", (_C[0], _C[1]), np.radians(90.0)),
        TablePlacement("one behind the other", (_C[0], _C[1]), 0.0),
        TablePlacement("diagonal", (_C[0], _C[1] + 0.05), np.radians(45.0)),
    ),
    "close_box": (
        TablePlacement("horizontal", (_C[0] + 0.10, _C[1] - 0.10), 0.0),
        TablePlacement("vertical", (_C[0] - 0.02, _C[1] + 0.02), np.radians(90.0)),
        TablePlacement("rotated", (_C[0], _C[1] + 0.03), np.radians(45.0)),
    ),
    "pour": (
        TablePlacement("straight", (_C[0], _C[1]), 0.0),
        TablePlacement("rotated", (_C[0], _C[1]), np.radians(30.0)),
        TablePlacement("moved", (_C[0] - 0.05, _C[1] + 0.12), 0.0),
    ),
}


def placement(skill: str, pose: int) -> TablePlacement:
    """The placement of ``skill``'s pose number ``pose`` (1, 2 or 3)."""
    if skill not in POSES:
        raise InvalidChoiceError("skill", skill, sorted(POSES))
    if not isinstance(pose, (int, np.integer)) or not 1 <= int(pose) <= len(POSES[skill]):
        raise InvalidChoiceError(f"pose of {skill}", pose, range(1, len(POSES[skill]) + 1))
    return POSES[skill][int(pose) - 1]


class PlacedScene:
    """Base of the task scenes: the object of attention stands at one of the skill's placements.

    Parameters
    ----------
    pose : int
        The placement number (1-based, see :func:`placement`).
    seed : int or None
        If given, the pose jitter comes from this seed instead of the World's generator.
    jitter : bool
        False places the object exactly at the nominal pose.
    """

    name: str

    def __init__(self, pose: int = 1, seed: int | None = None, jitter: bool = True):
        self.pose = int(pose)
        self.seed = seed
        self.jitter = jitter
        self.nominal: TablePlacement = placement(self.name, self.pose)
        self.placement_: TablePlacement | None = None

    def _place(self, rng: np.random.Generator) -> TablePlacement:
        """Draw this episode's placement (at ``build``), kept as ``placement_``.

        The scene's own seed, if it has one, wins over the World's generator ``rng``.
        """
        if self.seed is not None:
            rng = np.random.default_rng(self.seed)
        self.placement_ = self.nominal.jittered(rng if self.jitter else None)
        return self.placement_
