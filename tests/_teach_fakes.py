"""Small fakes of the robot, camera and perception for the teaching tests.

The fake camera sees a table (z = 0 plane of points) with a box of known pose
and size on it; the fake perception reports that box (or raises ObjectNotFound
when told to) and a 43-D feature vector computed from the points it is given,
so tests can check what was recorded against the fake world's ground truth.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

from keylfd.errors import ObjectNotFound
from keylfd.perception.cloud import PointCloud

BOX_SIZE = np.array([0.10, 0.06, 0.04])


def box_pose(x: float = 0.55, y: float = 0.0, yaw_deg: float = 30.0) -> np.ndarray:
    q = Rotation.from_euler("z", yaw_deg, degrees=True).as_quat(scalar_first=True)
    return np.concatenate([[x, y, BOX_SIZE[2] / 2], q])


def box_points(pose: np.ndarray, n_per_axis: int = 6) -> np.ndarray:
    """Points filling the box (a grid strictly inside it), robot frame, shape (n, 3)."""
    axes = [np.linspace(-s / 2 * 0.9, s / 2 * 0.9, n_per_axis) for s in BOX_SIZE]
    local = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    rot = Rotation.from_quat(pose[3:], scalar_first=True)
    return rot.apply(local) + pose[:3]


@dataclass
class FakeCapture:
    cloud: PointCloud


class FakeWorld:
    """Robot + camera + perception in one: the box can be moved, perception can be made to fail."""

    def __init__(self, pose: np.ndarray | None = None):
        self.box = box_pose() if pose is None else pose
        self.ee = np.array([0.4, 0.1, 0.3, 0.0, 1.0, 0.0, 0.0])
        self.compliant = False
        self.hand_closed = False
        self.fail_perception = False
        self.calls: list[str] = []
        self.followed: list[object] = []

    # Robot
    def ee_pose(self) -> np.ndarray:
        return self.ee.copy()

    def set_compliant(self, compliant: bool) -> None:
        self.calls.append(f"compliant={compliant}")
        self.compliant = compliant

    def close_hand(self) -> None:
        self.calls.append("close")
        self.hand_closed = True

    def open_hand(self) -> None:
        self.calls.append("open")
        self.hand_closed = False

    def follow(self, trajectory, on_keyframe=None, execute_unreachable=False):
        self.followed.append(trajectory)
        n = len(trajectory.keyframe_index)
        obs = tuple(on_keyframe(k, self) for k in range(n)) if on_keyframe else ()
        return type("Report", (), {"observations": obs, "executed": True, "reachable": True})()

    # Camera
    def capture(self) -> FakeCapture:
        # The table lies a little below the box so that the unoccluded fake table under it stays
        # outside the segment margin (a real overhead camera does not see under the box).
        table = np.stack(np.meshgrid(np.linspace(0.2, 0.9, 12), np.linspace(-0.4, 0.4, 12), [-0.015],
                                     indexing="ij"), axis=-1).reshape(-1, 3)
        box = box_points(self.box)
        xyz = np.concatenate([table, box])
        rgb = np.concatenate([np.full((len(table), 3), 90),
                              np.tile([200, 30, 30], (len(box), 1))]).astype(np.uint8)
        return FakeCapture(PointCloud(xyz[None], rgb[None]))

    # Perception
    def perceive(self, cloud: PointCloud, near=None):
        if self.fail_perception:
            raise ObjectNotFound("no object of attention in the cloud (fake)")
        pts = cloud.points()
        feats = np.concatenate([pts.mean(axis=0), [len(pts)], self.box, np.zeros(32)])
        return type("Percept", (),
                    {"features": feats, "box_pose": self.box.copy(), "box_size": BOX_SIZE.copy(),
                     "n_points": len(pts), "visible_fraction": 1.0})()
