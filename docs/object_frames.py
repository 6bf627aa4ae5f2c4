"""Draw each scene's object frame over the overhead camera's picture: docs/object_frames.png; run by hand.

The picture is the one ``keylfd sim render --skill S`` writes (left half: RGB of the
overhead camera, pose 1, seed 0); the axes (x red, y green, z blue, 10 cm) are the
scene's true object frame (``Scene.object_pose``), the frame ``move X Y Z ...`` of
``keylfd teach`` uses, projected with the camera's intrinsics and pose.

    MUJOCO_GL=egl .venv/bin/python docs/object_frames.py
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from keylfd.execution import poses

os.environ.setdefault("MUJOCO_GL", "egl")
#: Points of interest per scene, in the object frame (metres), from the scene modules.
MARKS = {
    "touch": [("red block (x = -0.10)", (-0.10, 0.0, 0.0), 22),
              ("blue block (x = +0.10)", (0.10, 0.0, 0.0), -14)],
    "close_box": [("hinge (x = -0.125, z = +0.075)", (-0.125, 0.0, 0.075), 16),
                  ("front (x = +0.125)", (0.125, 0.0, 0.0), 16)],
    "pour": [("bowl centre, rim at z = +0.035", (0.0, 0.0, 0.035), 16)],
}
AXIS = 0.10


def project(points: np.ndarray, cap) -> np.ndarray:
    """Pixel (u, v) of robot-frame points, shape (n, 3)."""
    cam = np.linalg.inv(cap.camera_pose)
    p = points @ cam[:3, :3].T + cam[:3, 3]
    uvw = p @ cap.intrinsics.T
    return uvw[:, :2] / uvw[:, 2:]


def main() -> None:
    from keylfd.sim.scenes import make_scene
    from keylfd.sim.world import World

    fig, axes = plt.subplots(1, 3, figsize=(12, 4.2))
    for ax, skill in zip(axes, ("touch", "close_box", "pour")):
        world = World(make_scene(skill, 1, 0), 0, camera=True)
        try:
            world.advance(0.3)
            cap = world.capture()
            obj = world.object_pose()
        finally:
            world.close()
        frame = poses.matrix_from_pose(obj)
        o = frame[:3, 3]
        tips = [o + AXIS * frame[:3, i] for i in range(3)]
        uv = project(np.array([o, *tips]), cap)
        ax.imshow(cap.rgb)
        for (u, v), colour, name in zip(uv[1:], ("red", "lime", "deepskyblue"), "xyz"):
            ax.annotate("", (u, v), uv[0], arrowprops={"arrowstyle": "-|>", "color": colour, "lw": 2.5})
            ax.text(u, v, f" {name}", color=colour, fontsize=13, weight="bold")
        for label, xyz, dv in MARKS[skill]:
            (u, v), = project(poses.object_to_robot(obj, np.array([*xyz, 1, 0, 0, 0]))[None, :3], cap)
            ax.plot(u, v, "o", ms=7, mfc="yellow", mec="black")
            ax.text(u + 6, v + dv, label, color="yellow", fontsize=8.5,
                    bbox={"facecolor": "black", "alpha": 0.55, "pad": 1.5, "lw": 0})
        c = uv[0]
        ax.set_xlim(c[0] - 150, c[0] + 150)
        ax.set_ylim(c[1] + 120, c[1] - 120)
        ax.set_title(f"{skill}: origin {np.round(o, 3).tolist()} m (robot frame)", fontsize=9)
        ax.axis("off")
    fig.suptitle("Object frames (x red, y green, z blue towards the camera; 10 cm arrows; "
                 "overhead camera, pose 1)", fontsize=11)
    fig.tight_layout()
    out = Path(__file__).with_name("object_frames.png")
    fig.savefig(out, dpi=80)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
