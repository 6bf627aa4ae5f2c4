"""The study's perceiver: one object tracked through a demonstration or an execution.

Goal keyframes are the object's features with its centroid and yaw relative to
the object's box at the first keyframe (paper Sec. 5.1); the perceiver keeps
that origin, finds the object again near where it was, and tells an occluded
object (too few of the points seen before) from a visible one.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from keylfd.execution import poses
from keylfd.errors import ObjectNotFound
from keylfd.perception import perceive
from keylfd.perception.box import wrap_turn
from keylfd.perception.features import CENTROID, YAW
from keylfd.perception.percept import Percept, PerceptionParams
from keylfd.sim.scenes.placements import placement

#: Fewest object points at a keyframe, as a fraction of the most seen before in the demonstration:
#: below it the object counts as hidden (the arm or the teacher's hand over it) and the keyframe as unusable.
MIN_VISIBLE = 0.05


class TrackingPerceiver:
    """``perceive(cloud, near=None) -> Percept`` that tracks one object through a demonstration.

    ``near=None`` starts a new demonstration: the object is the candidate nearest
    the expected position (:meth:`expect`: where the experimenter placed it), its
    frame the one perception gives it (:func:`keylfd.perception.perceive`: the
    object's own asymmetry, e.g. the open lid behind a box, else the frame nearest
    yaw 0).  Later calls track from the previous keyframe -- nearest candidate,
    and of the box's symmetric frames the one nearest the previous yaw -- and
    return features with centroid and yaw relative to the first keyframe's box.

    Parameters
    ----------
    min_visible : float
        Fewest points, as a fraction of the most seen so far in the demonstration.
    max_jump : float
        Farthest the box centre may be from the previous keyframe's (m): anything farther is
        something else (the arm, a hand), the object itself is hidden.
    params : PerceptionParams
    """

    def __init__(self, min_visible: float = MIN_VISIBLE, max_jump: float = 0.2,
                 params: PerceptionParams = PerceptionParams()):
        self.min_visible = float(min_visible)
        self.max_jump = float(max_jump)
        self.params = params
        self.expected_xy = np.zeros(2)
        self._origin: np.ndarray | None = None
        self._prev_yaw = 0.0
        self._prev_xyz = np.zeros(3)
        self._most = 0

    def expect(self, xy) -> None:
        """Where (robot-frame x, y) the object was placed: the first keyframe takes the nearest candidate."""
        self.expected_xy = np.asarray(xy, dtype=float)[:2]

    def expect_placement(self, skill: str, pose: int) -> None:
        """Expect ``skill``'s object at its nominal placement ``pose`` (where the experimenter set it up)."""
        self.expect(placement(skill, pose).xy)

    def new_origin(self) -> None:
        """Keep tracking the object, but make the next call's box the origin of the relative features.

        For an execution: the object was found before the arm moved (unoccluded); the
        first action keyframe then starts the goal sequence, as a demonstration's first
        keyframe does, without choosing the object afresh next to the arm and what it holds.
        """
        self._origin = None

    def __call__(self, cloud, near=None) -> Percept:
        first = near is None
        if first:
            self._origin, self._most = None, 0
            target, ref = np.array([*self.expected_xy, 0.05]), None
        else:
            target, ref = self._prev_xyz, self._prev_yaw
        origin = first or self._origin is None
        p = perceive(cloud, target, reference_yaw=ref, expected_points=self._most or None, params=self.params)
        if not first and np.linalg.norm(p.box_pose[:3] - target) > self.max_jump:
            raise ObjectNotFound("object not found where it was: the nearest candidate is "
                                 f"{np.linalg.norm(p.box_pose[:3] - target):.2f} m away (at most "
                                 f"{self.max_jump} m)")
        if not first and p.visible_fraction < self.min_visible:
            raise ObjectNotFound(f"object occluded: {p.n_points} points, {p.visible_fraction:.0%} of the "
                                 f"{self._most} seen before (need {self.min_visible:.0%})")
        yaw, box = float(p.yaw), np.asarray(p.box_pose, dtype=np.float64)
        if origin:
            self._origin = box
        features = np.array(p.features, dtype=np.float64)
        rel = poses.robot_to_object(self._origin, box)
        features[CENTROID] = 0.0 if origin else rel[:3]
        features[YAW] = 0.0 if origin else float(wrap_turn(yaw - yaw_of(self._origin)))
        self._prev_xyz, self._prev_yaw = box[:3].copy(), yaw
        self._most = max(self._most, int(p.n_points))
        return dataclasses.replace(p, features=features)


def yaw_of(pose: np.ndarray) -> float:
    """Rotation (rad) about z of a pose (7,) whose z-axis is vertical, as an upright box's."""
    w, z = float(pose[3]), float(pose[6])
    return 2.0 * np.arctan2(z, w)
