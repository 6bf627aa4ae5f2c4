"""The fixed part of the World's model: floor, table, arm pedestal, lights, overhead camera.

Geometry comes from :mod:`keylfd.sim.layout` (robot frame = MuJoCo world frame).
"""

from __future__ import annotations

import mujoco
import numpy as np

from keylfd.sim import layout

#: Height of the table top above the floor.
TABLE_HEIGHT = 0.75
#: Name of the overhead camera in the model.
CAMERA_NAME = "overhead"


def add_workplace(spec: mujoco.MjSpec, camera: bool) -> None:
    """Floor, table, arm pedestal, lights and the overhead camera (robot frame = world frame)."""
    wb = spec.worldbody
    floor_z = layout.TABLE_TOP_Z - TABLE_HEIGHT
    g = mujoco.mjtGeom
    wb.add_geom(
        name="floor", type=g.mjGEOM_PLANE, size=[3, 3, 0.1], pos=[0, 0, floor_z], rgba=[0.55, 0.55, 0.52, 1]
    )
    table = wb.add_body(name="table", pos=[*layout.TABLE_CENTRE_XY, layout.TABLE_TOP_Z])
    hx, hy = layout.TABLE_HALF_XY
    th = layout.TABLE_THICKNESS
    table.add_geom(
        name="table_top",
        type=g.mjGEOM_BOX,
        size=[hx, hy, th / 2],
        pos=[0, 0, -th / 2],
        rgba=[0.72, 0.6, 0.45, 1],
        friction=[0.7, 0.01, 0.001],
    )
    leg_h = (TABLE_HEIGHT - th) / 2
    for sx in (-1, 1):
        for sy in (-1, 1):
            table.add_geom(
                type=g.mjGEOM_BOX,
                size=[0.025, 0.025, leg_h],
                pos=[sx * (hx - 0.04), sy * (hy - 0.04), -th - leg_h],
                rgba=[0.4, 0.35, 0.3, 1],
            )
    ped_h = TABLE_HEIGHT / 2
    wb.add_geom(
        name="pedestal",
        type=g.mjGEOM_BOX,
        size=[0.12, 0.12, ped_h],
        pos=[-0.03, 0, layout.TABLE_TOP_Z - ped_h],
        rgba=[0.3, 0.3, 0.32, 1],
    )
    # Lights: an up-facing surface gets ambient + headlight + sun = 0.75 of its albedo (plus a little
    # specular), so the white bowl (albedo 0.92) renders at ~0.7 of white (before the camera's exposure)
    # and does not clip even with 30 % more light; keylfd.sim.camera.Exposure sets the image brightness.
    wb.add_light(
        name="sun",
        pos=[0.6, 0, 3.0],
        dir=[0, 0, -1],
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        castshadow=0,
        diffuse=[0.32, 0.32, 0.32],
        specular=[0.07, 0.07, 0.07],
    )
    spec.visual.headlight.diffuse = [0.25, 0.25, 0.25]
    spec.visual.headlight.ambient = [0.18, 0.18, 0.18]
    spec.visual.headlight.specular = [0.035, 0.035, 0.035]
    if camera:
        pos = np.asarray(layout.CAMERA_POSITION, dtype=float)
        fwd = np.asarray(layout.CAMERA_TARGET, dtype=float) - pos
        fwd /= np.linalg.norm(fwd)
        z = -fwd  # MuJoCo cameras look along their -z axis
        up_hint = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
        x = np.cross(up_hint, z)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        quat = np.empty(4)
        mujoco.mju_mat2Quat(quat, np.column_stack([x, y, z]).ravel())
        # Image up = away from the robot (+x) for the default straight-down view.
        wb.add_camera(name=CAMERA_NAME, pos=pos, quat=quat, fovy=layout.FOV_DEG[1])
