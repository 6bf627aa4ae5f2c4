"""The simulated world mirrored in a viser scene: MuJoCo geoms as meshes, keyframe and state frames.

What is drawn comes from :func:`keylfd.teach.frontends.simulation.scene_geometry` and
:func:`~keylfd.teach.frontends.simulation.body_poses` (this module imports no simulator).
Every body becomes a viser frame node ``/sim/b<id>`` whose pose follows its
position and quaternion; every visible geom becomes a mesh child of its
body's node at its fixed body-frame offset (:class:`~keylfd.teach.frontends.simulation.GeomShape`),
so one update per *moving* body moves all its geoms.
Bodies welded to the world are placed once.  The meshes come from
``trimesh.creation`` (a hard dependency of viser): boxes, icospheres (spheres,
scaled for ellipsoids), capsules and cylinders with MuJoCo's size conventions
(half sizes; a capsule's size[1] is half the length of its cylindrical part).
The floor plane is drawn as a grid.

All poses are in the robot frame (= MuJoCo's world frame); viser's ``wxyz``
is the same scalar-first quaternion convention as keylfd's poses.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from typing import TYPE_CHECKING, Any

import numpy as np
import trimesh

from keylfd.execution import poses
from keylfd.errors import KeylfdError

if TYPE_CHECKING:
    from keylfd.teach.frontends.simulation import SceneGeometry

#: A body is re-sent when it moved more than this (metres) or turned more than ANGLE_EPS (radians).
POSITION_EPS = 2e-4
ANGLE_EPS = 2e-3
#: Largest number of camera points sent to the browser (the full cloud is 640 x 480).
MAX_CLOUD_POINTS = 80_000


def geom_mesh(kind: str, size: np.ndarray, vertices: np.ndarray | None = None,
              faces: np.ndarray | None = None) -> trimesh.Trimesh | None:
    """A triangle mesh of one geom in the geom's own frame; None for planes and unknown kinds.

    Parameters
    ----------
    kind : str
        :attr:`keylfd.teach.frontends.simulation.GeomShape.kind`.
    size : array, shape (3,)
        MuJoCo's half sizes / radii.
    vertices, faces : arrays, shapes (V, 3), (F, 3), optional
        The triangles of a "mesh".
    """
    if kind == "box":
        return trimesh.creation.box(extents=2 * np.asarray(size[:3], dtype=float))
    if kind == "sphere":
        return trimesh.creation.icosphere(subdivisions=2, radius=float(size[0]))
    if kind == "ellipsoid":
        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        m.vertices = m.vertices * np.asarray(size[:3], dtype=float)
        return m
    if kind == "capsule":
        return trimesh.creation.capsule(height=2 * float(size[1]), radius=float(size[0]), count=[16, 16])
    if kind == "cylinder":
        return trimesh.creation.cylinder(radius=float(size[0]), height=2 * float(size[1]), sections=24)
    if kind == "mesh" and vertices is not None and faces is not None:
        return trimesh.Trimesh(vertices, faces, process=False)
    return None


def _angle(q1: np.ndarray, q2: np.ndarray) -> float:
    return float(2 * np.arccos(min(1.0, abs(float(np.dot(q1, q2))))))


def learned_state_frames(skill: Any, object_pose: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """Labelled robot-frame poses, shape (7,) each, of a Skill's action-model state means at ``object_pose``
    (7,)."""
    means = poses.project_to_se3(np.asarray(skill.action_model.means_, dtype=float), "action model means")
    return [(f"s{i}", p) for i, p in enumerate(poses.object_to_robot(poses.check_pose(object_pose), means))]


#: Frames closer than this share one label.
LABEL_MERGE_M = 0.01


def merged_labels(points: list[tuple[str, np.ndarray]],
                  within: float = LABEL_MERGE_M) -> list[tuple[str, np.ndarray]]:
    """(text, position (3,)) of one label per spot: labels whose positions lie within ``within`` of a
    spot's first are joined with " · " and shown at that first position (greedy, in order)."""
    spots: list[tuple[list[str], np.ndarray]] = []
    for label, xyz in points:
        xyz = np.asarray(xyz, dtype=np.float64)
        for texts, where in spots:
            if np.linalg.norm(xyz - where) < within:
                texts.append(label)
                break
        else:
            spots.append(([label], xyz))
    return [(" · ".join(texts), where) for texts, where in spots]


def learned_frames_seen(skill: Any, world: Any, perceive: Any, near: np.ndarray | None
                        ) -> tuple[list[tuple[str, np.ndarray]], str]:
    """:func:`learned_state_frames` at the object pose perception gives now, and a note ("" if none).

    Where perception finds no object the true pose (the simulator's) stands in, and the note says so.
    """
    if perceive is None:
        from keylfd.perception import perceive
    try:
        obj = poses.check_pose(perceive(world.capture().cloud, near=near).box_pose, "perceived object pose")
        note = ""
    except KeylfdError as err:
        note = f"learned states shown at the true object pose (perception: {err})"
        obj = world.object_pose()
    return learned_state_frames(skill, obj), note


class SceneMirror:
    """A simulated scene (its SceneGeometry and body poses) shown in a viser scene.

    Parameters
    ----------
    scene : viser.SceneApi
        ``server.scene``.
    root : str
        Scene-tree prefix of everything this mirror adds.
    """

    def __init__(self, scene: Any, root: str = "/sim"):
        self.scene = scene
        self.root = root
        self._key: int | None = None
        self._bodies: dict[int, Any] = {}
        self._sent: dict[int, np.ndarray] = {}
        self._moving: np.ndarray = np.zeros(0, dtype=int)
        self._overlays: dict[str, list[Any]] = {}
        self.n_geoms_ = 0
        # The refresh thread may update while a command rebuilds the world: one at a time.
        self._lock = threading.RLock()

    # -- the physical scene -----------------------------------------------------------
    def build(self, geometry: SceneGeometry, positions: np.ndarray, quats: np.ndarray) -> None:
        """(Re)create all nodes for ``geometry`` with bodies at ``positions`` (B, 3), ``quats`` (B, 4).

        Call again after the World was rebuilt.
        """
        with self._lock:
            self._build(geometry, positions, quats)

    def _build(self, geometry: SceneGeometry, positions: np.ndarray, quats: np.ndarray) -> None:
        for handle in self._bodies.values():
            handle.remove()
        self._bodies, self._sent = {}, {}
        self.n_geoms_ = 0
        for b in range(geometry.n_bodies):
            self._bodies[b] = self.scene.add_frame(f"{self.root}/b{b}", show_axes=False,
                                                   position=positions[b].copy(), wxyz=quats[b].copy())
            self._sent[b] = np.concatenate([positions[b], quats[b]])
        for g in geometry.geoms:
            name = f"{self.root}/b{g.body}/g{g.geom}"
            if g.kind == "plane":
                self.scene.add_grid(name, width=3.0, height=3.0, cell_size=0.1, section_size=0.5,
                                    position=(0.5, 0.0, float(g.pos[2])))
                continue
            mesh = geom_mesh(g.kind, g.size, g.vertices, g.faces)
            if mesh is None:
                continue
            self.scene.add_mesh_simple(
                name, np.asarray(mesh.vertices, dtype=np.float32), np.asarray(mesh.faces, dtype=np.uint32),
                color=tuple(int(255 * c) for c in g.rgba[:3]),
                opacity=None if g.rgba[3] >= 1.0 else float(g.rgba[3]),
                position=g.pos.copy(), wxyz=g.quat.copy(), flat_shading=False)
            self.n_geoms_ += 1
        # Bodies welded to the world (the table, a static bowl) never move; skip them when updating.
        self._moving = geometry.moving
        self._key = geometry.key

    def update(self, key: int, positions: np.ndarray, quats: np.ndarray,
               geometry: Callable[[], SceneGeometry]) -> int:
        """Send the poses, ``positions`` (B, 3) and ``quats`` (B, 4), of the bodies that moved since the
        last update; returns how many were sent.

        Rebuilds the nodes first (from ``geometry()``) when ``key`` is not the scene last built.
        """
        with self._lock:
            if self._key != key:
                self._build(geometry(), positions, quats)
                return len(self._bodies)
            return self._update(positions, quats)

    def _update(self, positions: np.ndarray, quats: np.ndarray) -> int:
        n = 0
        for b in self._moving:
            pos, quat = positions[b], quats[b]
            last = self._sent[b]
            if np.linalg.norm(pos - last[:3]) < POSITION_EPS and _angle(quat, last[3:]) < ANGLE_EPS:
                continue
            handle = self._bodies[b]
            handle.position = pos.copy()
            handle.wxyz = quat.copy()
            self._sent[b] = np.concatenate([pos, quat])
            n += 1
        return n

    # -- overlays: point cloud, keyframes, learned states ---------------------------------
    def clear(self, group: str) -> None:
        for handle in self._overlays.pop(group, []):
            handle.remove()

    def show_cloud(self, cloud: Any, point_size: float = 0.003) -> int:
        """Show a PointCloud's valid points (subsampled to MAX_CLOUD_POINTS); returns how many."""
        self.clear("cloud")
        xyz, rgb = cloud.points(), cloud.colors()
        if len(xyz) > MAX_CLOUD_POINTS:
            keep = np.linspace(0, len(xyz) - 1, MAX_CLOUD_POINTS).astype(int)
            xyz, rgb = xyz[keep], rgb[keep]
        handle = self.scene.add_point_cloud("/overlay/cloud", np.asarray(xyz, dtype=np.float32),
                                            np.asarray(rgb, dtype=np.uint8), point_size=point_size)
        self._overlays["cloud"] = [handle]
        return len(xyz)

    def show_frames(self, group: str, frames: list[tuple[str, np.ndarray]], colour: tuple[int, int, int],
                    axes_length: float = 0.05) -> None:
        """Replace the frames of ``group``: one coordinate frame per (label, pose (7,)) pair.

        Frames at the same spot (within :data:`LABEL_MERGE_M`, e.g. "go here" then "close your
        hand" without moving) get one label listing them all, instead of labels drawn over each other.
        """
        self.clear(group)
        handles = []
        checked = [(label, poses.check_pose(pose, f"{group} frame {i}"))
                   for i, (label, pose) in enumerate(frames)]
        for i, (_, p) in enumerate(checked):
            handles.append(self.scene.add_frame(f"/overlay/{group}/f{i}", axes_length=axes_length,
                                                axes_radius=axes_length / 12, origin_radius=axes_length / 6,
                                                origin_color=colour, position=p[:3], wxyz=p[3:]))
        for i, (text, where) in enumerate(merged_labels([(label, p[:3]) for label, p in checked])):
            handles.append(self.scene.add_label(f"/overlay/{group}/l{i}", text,
                                                position=where + np.array([0.0, 0.0, 0.02])))
        self._overlays[group] = handles
