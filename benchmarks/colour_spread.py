"""Run-to-run spread of an unchanged object's colour as the robot sees it (issue 19, item 3; run by hand).

    MUJOCO_GL=egl .venv/bin/python benchmarks/colour_spread.py [--runs 6] [--pose 1] [--skills pour close_box]

For each skill, ``--runs`` executions like the monitoring benchmark's expert runs
(the same derived seeds, so each has its own scene jitter; the scene carries the
simulated teacher's body, parked under the table until used).  Moments, none of
which changes the object: "start" (the object perceived before anything moves),
"teacher leans" (the teacher's upper body reaching in over the table beyond the
object, as a teacher leans to watch; the object stays in view), "teacher away"
(parked again), then the expert's plan placed in the perceived frame and
followed to keyframes 0 and 1, before the arm has touched anything (the lid is
still up, the bowl still empty), where the motion stops.  At each moment:

* ``luma``: the luminance (Rec. 601) of perception's mean object colour
  (features ``mean_r..mean_b``); its range over the runs is the spread asked
  about.  It mixes the exposure with which of the object's surfaces are visible
  (the bowl's bright bottom, its dark walls);
* ``same px``: the mean absolute luminance change, since "start", of the object's
  pixels visible in both frames (the simulator's segmentation): the exposure's
  part alone;
* ``rel``: for the other remedy the issue names (colour relative to the table in
  the same frame), ``luma`` over the mean luminance of the table's pixels (within
  1 cm of perception's table plane, not the object, not the robot), times the
  mean table luminance of all frames;
* the largest share of the object's pixels, and of the frame's, with a channel
  at 255 (saturation).
"""

from __future__ import annotations

import argparse

import mujoco
import numpy as np

from keylfd.errors import ObjectNotFound
from keylfd.perception import fit_table
from keylfd.robot import STOP
from keylfd.sim.expert import prepare_hand
from keylfd.sim.scenes import make_scene
from keylfd.sim.scenes.teacher_hand import PARKED, WithTeacherHand
from keylfd.sim.world import World
from keylfd.study.collect.tracking import TrackingPerceiver
from keylfd.study.seeds import SKILL_CODES, derived_seed
from keylfd.study.trials.benchmark import SEED_OFFSET, variant_plan

LUMA = np.array([0.299, 0.587, 0.114])
MOMENTS = ("start", "teacher leans", "teacher away", "keyframe 0", "keyframe 1")
#: The object of attention's root body per skill (everything hanging from it, e.g. the lid, included).
OBJECT_BODY = {"pour": "bowl", "close_box": "box"}


def object_pixels(world) -> np.ndarray:
    """The object's pixels, bool (H, W), from the renderer's segmentation (ground truth)."""
    m = world.model
    root = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, OBJECT_BODY[world.scene.name])
    return world.camera.geom_pixels(np.flatnonzero(m.body_rootid[m.geom_bodyid] == root))


def look(world, perceiver: TrackingPerceiver, near) -> dict:
    """What one frame shows of the object (see the module docstring)."""
    cap = world.capture()
    cloud, rgb = cap.cloud, cap.rgb.reshape(-1, 3).astype(np.float64)
    truth = object_pixels(world).ravel()
    out = {"pixel_luma": rgb @ LUMA, "truth": truth,
           "object_saturated": float((rgb[truth] >= 255).any(axis=1).mean()),
           "frame_saturated": float((cap.rgb >= 255).any(axis=2).mean())}
    try:
        p = perceiver(cloud, near=near)
    except ObjectNotFound:
        return out
    xyz = cloud.xyz.reshape(-1, 3)
    finite = np.isfinite(xyz[:, 2])
    on_table = np.zeros(len(xyz), dtype=bool)
    table = fit_table(cloud.xyz, cloud.viewpoint, random_state=0)
    on_table[finite] = np.abs(table.height(xyz[finite])) < 0.01
    on_table[p.indices] = False
    if cloud.self_mask is not None:
        on_table &= ~cloud.self_mask.ravel()
    out.update(luma=float(np.asarray(p.features[:3]) @ LUMA), table_luma=float((rgb[on_table] @ LUMA).mean()))
    return out


def one_run(skill: str, pose: int, seed: int) -> list[dict]:
    """The five moments of one run (benchmark seeding)."""
    scene = WithTeacherHand(make_scene(skill, pose, seed=derived_seed(seed, 1)))
    world = World(scene, seed=derived_seed(seed, 2))
    try:
        prepare_hand(world)
        perceiver = TrackingPerceiver()
        perceiver.expect_placement(skill, pose)
        first = perceiver(world.capture().cloud)
        near = first.box_pose[:3]
        out = [look(world, perceiver, near)]
        # Leaning in from the far side of the table: the body starts 15 cm before this point (beyond the
        # object's footprint, so that the object stays in view) and reaches out of the view.
        world.scene.place_body(world, near + [0.30, 0.0, 0.35])
        out.append(look(world, perceiver, near))
        world.scene.place_body(world, PARKED)
        out.append(look(world, perceiver, near))
        plan = variant_plan(skill, "expert", world.ee_pose())

        def observe(k, w):  # noqa: ANN001, ANN202 - keylfd.robot.STOP or None
            if k == 0:
                perceiver.new_origin()
            out.append(look(w, perceiver, near))
            return STOP if k >= 1 else None

        world.follow(plan(None, first.box_pose), on_keyframe=observe)
        return out
    finally:
        world.close()


def same_pixel_change(a: dict, b: dict) -> float:
    """Mean |luminance change| of the object's pixels visible in both frames (nan if none)."""
    both = a["truth"] & b["truth"]
    return float(np.abs(a["pixel_luma"][both] - b["pixel_luma"][both]).mean()) if both.any() else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=6)
    ap.add_argument("--pose", type=int, default=1)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--skills", nargs="+", default=["pour", "close_box"])
    args = ap.parse_args()
    for skill in args.skills:
        code = SKILL_CODES[skill]
        seeds = [derived_seed(args.seed, code, args.pose, SEED_OFFSET + i) for i in range(args.runs)]
        runs = [one_run(skill, args.pose, s) for s in seeds]
        table_mean = np.mean([m["table_luma"] for r in runs for m in r if "table_luma" in m])
        print(f"{skill}, pose {args.pose}, {args.runs} runs (benchmark seeds)")
        for j, name in enumerate(MOMENTS):
            seen = [r[j] for r in runs if len(r) > j]
            found = [m for m in seen if "luma" in m]
            luma = np.array([m["luma"] for m in found])
            rel = np.array([m["luma"] / m["table_luma"] * table_mean for m in found])
            same = [same_pixel_change(r[0], r[j]) for r in runs if len(r) > j]
            spread = (f"luma {luma.min():6.1f}..{luma.max():6.1f} (range {np.ptp(luma):5.1f}), "
                      f"rel range {np.ptp(rel):5.1f}" if len(found) else "object not perceived")
            sat = [max(m[k] for m in seen) for k in ("object_saturated", "frame_saturated")]
            print(f"  {name:13s} {spread}; same px |change| max {np.nanmax(same):5.1f}; saturated max: "
                  f"object {sat[0]:.4f}, frame {sat[1]:.4f} (perceived {len(found)}/{len(seen)})")


if __name__ == "__main__":
    main()
