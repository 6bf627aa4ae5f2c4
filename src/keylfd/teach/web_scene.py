"""The simulated world mirrored in a viser scene: MuJoCo geoms as meshes, keyframe and state frames.

Every MuJoCo body becomes a viser frame node ``/sim/b<id>`` whose pose follows
``data.xpos`` / ``data.xquat``; every visible geom becomes a mesh child of its
body's node at its fixed body-frame offset (``model.geom_pos`` /
``model.geom_quat``), so one update per *moving* body moves all its geoms.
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
from typing import Any

import mujoco
import numpy as np
import trimesh

from keylfd import poses
from keylfd.errors import KeylfdError

#: A body is re-sent when it moved more than this (metres) or turned more than ANGLE_EPS (radians).
POSITION_EPS = 2e-4
ANGLE_EPS = 2e-3
#: Largest number of camera points sent to the browser (the full cloud is 640 x 480).
MAX_CLOUD_POINTS = 80_000


def geom_mesh(geom_type: int, size: np.ndarray, model: mujoco.MjModel | None = None,
              mesh_id: int = -1) -> trimesh.Trimesh | None:
    """A triangle mesh of one MuJoCo geom in the geom's own frame; None for planes and unknown types.

    Parameters
    ----------
    geom_type : int
        ``mujoco.mjtGeom`` value.
    size : array, shape (3,)
        ``model.geom_size`` row (MuJoCo's half sizes / radii).
    model, mesh_id
        For ``mjGEOM_MESH``: the model and ``model.geom_dataid`` of the geom.
    """
    g = mujoco.mjtGeom
    t = int(geom_type)
    if t == g.mjGEOM_BOX:
        return trimesh.creation.box(extents=2 * np.asarray(size[:3], dtype=float))
    if t == g.mjGEOM_SPHERE:
        return trimesh.creation.icosphere(subdivisions=2, radius=float(size[0]))
    if t == g.mjGEOM_ELLIPSOID:
        m = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
        m.vertices = m.vertices * np.asarray(size[:3], dtype=float)
        return m
    if t == g.mjGEOM_CAPSULE:
        return trimesh.creation.capsule(height=2 * float(size[1]), radius=float(size[0]), count=[16, 16])
    if t == g.mjGEOM_CYLINDER:
        return trimesh.creation.cylinder(radius=float(size[0]), height=2 * float(size[1]), sections=24)
    if t == g.mjGEOM_MESH and model is not None and mesh_id >= 0:
        v0, nv = model.mesh_vertadr[mesh_id], model.mesh_vertnum[mesh_id]
        f0, nf = model.mesh_faceadr[mesh_id], model.mesh_facenum[mesh_id]
        return trimesh.Trimesh(model.mesh_vert[v0 : v0 + nv].copy(), model.mesh_face[f0 : f0 + nf].copy(),
                               process=False)
    return None


def geom_rgba(model: mujoco.MjModel, geom: int) -> np.ndarray:
    """Colour of a geom, shape (4,) in 0..1: its material's if it has one (as MuJoCo renders it)."""
    mat = int(model.geom_matid[geom])
    return np.asarray(model.mat_rgba[mat] if mat >= 0 else model.geom_rgba[geom], dtype=float)


def _angle(q1: np.ndarray, q2: np.ndarray) -> float:
    return float(2 * np.arccos(min(1.0, abs(float(np.dot(q1, q2))))))


def learned_state_frames(skill: Any, object_pose: np.ndarray) -> list[tuple[str, np.ndarray]]:
    """Labelled robot-frame poses, shape (7,) each, of a Skill's action-model state means at ``object_pose`` (7,)."""
    means = poses.project_to_se3(np.asarray(skill.action_model.means_, dtype=float), "action model means")
    return [(f"s{i}", p) for i, p in enumerate(poses.object_to_robot(poses.check_pose(object_pose), means))]


#: Frames closer than this share one label.
LABEL_MERGE_M = 0.01


def merged_labels(points: list[tuple[str, np.ndarray]], within: float = LABEL_MERGE_M) -> list[tuple[str, np.ndarray]]:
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
    """MuJoCo model + data shown in a viser scene.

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
        self._model_id: int | None = None
        self._bodies: dict[int, Any] = {}
        self._sent: dict[int, np.ndarray] = {}
        self._moving: np.ndarray = np.zeros(0, dtype=int)
        self._overlays: dict[str, list[Any]] = {}
        self.n_geoms_ = 0
        # The refresh thread may update while a command rebuilds the world: one at a time.
        self._lock = threading.RLock()

    # -- the physical scene -----------------------------------------------------------
    def build(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """(Re)create all nodes for ``model``; call again after the World was rebuilt."""
        with self._lock:
            self._build(model, data)

    def _build(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        for handle in self._bodies.values():
            handle.remove()
        self._bodies, self._sent = {}, {}
        self.n_geoms_ = 0
        for b in range(model.nbody):
            self._bodies[b] = self.scene.add_frame(f"{self.root}/b{b}", show_axes=False,
                                                   position=data.xpos[b].copy(), wxyz=data.xquat[b].copy())
            self._sent[b] = np.concatenate([data.xpos[b], data.xquat[b]])
        for gid in range(model.ngeom):
            rgba = geom_rgba(model, gid)
            if rgba[3] <= 0.0:
                continue
            body = int(model.geom_bodyid[gid])
            if int(model.geom_type[gid]) == mujoco.mjtGeom.mjGEOM_PLANE:
                z = float(data.geom_xpos[gid][2])
                self.scene.add_grid(f"{self.root}/b{body}/g{gid}", width=3.0, height=3.0, cell_size=0.1,
                                    section_size=0.5, position=(0.5, 0.0, z - float(data.xpos[body][2])))
                continue
            mesh = geom_mesh(int(model.geom_type[gid]), model.geom_size[gid], model, int(model.geom_dataid[gid]))
            if mesh is None:
                continue
            self.scene.add_mesh_simple(
                f"{self.root}/b{body}/g{gid}", np.asarray(mesh.vertices, dtype=np.float32),
                np.asarray(mesh.faces, dtype=np.uint32), color=tuple(int(255 * c) for c in rgba[:3]),
                opacity=None if rgba[3] >= 1.0 else float(rgba[3]), position=model.geom_pos[gid].copy(),
                wxyz=model.geom_quat[gid].copy(), flat_shading=False)
            self.n_geoms_ += 1
        # Bodies welded to the world (the table, a static bowl) never move; skip them when updating.
        self._moving = np.array([b for b in range(1, model.nbody) if int(model.body_weldid[b]) != 0], dtype=int)
        self._model_id = id(model)

    def update(self, model: mujoco.MjModel, data: mujoco.MjData) -> int:
        """Send the poses of the bodies that moved since the last update; returns how many were sent.

        Rebuilds the nodes first when ``model`` is not the model last built.
        """
        with self._lock:
            return self._update(model, data)

    def _update(self, model: mujoco.MjModel, data: mujoco.MjData) -> int:
        if self._model_id != id(model):
            self._build(model, data)
            return len(self._bodies)
        n = 0
        for b in self._moving:
            pos, quat = data.xpos[b], data.xquat[b]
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
        checked = [(label, poses.check_pose(pose, f"{group} frame {i}")) for i, (label, pose) in enumerate(frames)]
        for i, (_, p) in enumerate(checked):
            handles.append(self.scene.add_frame(f"/overlay/{group}/f{i}", axes_length=axes_length,
                                                axes_radius=axes_length / 12, origin_radius=axes_length / 6,
                                                origin_color=colour, position=p[:3], wxyz=p[3:]))
        for i, (text, where) in enumerate(merged_labels([(label, p[:3]) for label, p in checked])):
            handles.append(self.scene.add_label(f"/overlay/{group}/l{i}", text,
                                                position=where + np.array([0.0, 0.0, 0.02])))
        self._overlays[group] = handles
