"""Perception speed: one 640 x 480 cloud -> 43-D goal vector, on one core, against Open3D.

Run by hand::

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/bench_perception.py [--repeats 200]

Prints the median (and fastest) time of :func:`keylfd.perception.perceive`, a
per-stage breakdown, the time of the equivalent Open3D pipeline (RANSAC
``segment_plane``, ``cluster_dbscan``, ``estimate_normals``,
``compute_fpfh_feature``, ``get_oriented_bounding_box``) on the same cloud,
and their ratio.  Open3D is the ``bench`` extra (``pip install open3d-cpu``);
without it only keylfd is timed.  Targets: <= 10 ms median, >= 10x Open3D.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

import numpy as np
from threadpoolctl import threadpool_limits

from keylfd.perception import describe, fit_table, perceive, segment_objects
from raycast import cloud_of, solid_box


def _median_ms(fn, repeats: int) -> tuple[float, float, float]:
    """Median wall time, fastest wall time and median CPU time of the process (ms).

    CPU time is what one core spends on the call, unaffected by other processes taking the core.
    """
    fn()
    wall, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return 1e3 * float(np.median(wall)), 1e3 * float(np.min(wall)), 1e3 * float(np.median(cpu))


def _open3d_pipeline(o3d, xyz: np.ndarray, rgb: np.ndarray):
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(xyz))
    pcd.colors = o3d.utility.Vector3dVector(rgb)
    _, inliers = pcd.segment_plane(distance_threshold=0.01, ransac_n=3, num_iterations=100)
    rest = pcd.select_by_index(inliers, invert=True)
    labels = np.asarray(rest.cluster_dbscan(eps=0.015, min_points=10))
    biggest = np.bincount(labels[labels >= 0]).argmax()
    obj = rest.select_by_index(np.flatnonzero(labels == biggest))
    obj.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=0.01, max_nn=30))
    search = o3d.geometry.KDTreeSearchParamHybrid(radius=0.025, max_nn=100)
    fpfh = o3d.pipelines.registration.compute_fpfh_feature(obj, search)
    box = obj.get_oriented_bounding_box()
    return np.asarray(fpfh.data), box, len(obj.points)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=200)
    parser.add_argument("--open3d-repeats", type=int, default=5)
    args = parser.parse_args()
    size = (0.27, 0.26, 0.12)
    cloud = cloud_of(solid_box(0.55, 0.0, size, 0.3), 640, 480, seed=0)
    with threadpool_limits(limits=1):
        p = perceive(cloud)
        print(f"cloud 640 x 480, {cloud.n_valid} measured points; object {p.n_points} points")
        print(f"load average before timing: {os.getloadavg()[0]:.2f} (other processes share the 2 cores)")
        print(f"box {np.round(p.box_size, 4)} (true {size}), yaw {np.degrees(p.yaw):.2f} deg (true 17.19)")
        med, best, cpu = _median_ms(lambda: perceive(cloud), args.repeats)
        print(f"keylfd perceive: median {med:.2f} ms, fastest {best:.2f} ms, median CPU {cpu:.2f} ms "
              f"over {args.repeats} runs")
        table = fit_table(cloud.xyz, cloud.viewpoint)
        seg = segment_objects(cloud.xyz, cloud.rgb, table)
        for name, fn in [
            ("  table RANSAC + refit", lambda: fit_table(cloud.xyz, cloud.viewpoint)),
            ("  segmentation", lambda: segment_objects(cloud.xyz, cloud.rgb, table)),
            ("  box + normals + features", lambda: describe(cloud, seg.objects[0], table)),
        ]:
            m, b, c = _median_ms(fn, args.repeats)
            print(f"{name}: median {m:.2f} ms, fastest {b:.2f} ms, median CPU {c:.2f} ms")
        try:
            import open3d as o3d
        except ImportError:
            print("open3d not installed (pip install open3d-cpu, the 'bench' extra): no comparison")
            return 0
        xyz = cloud.points()
        rgb = cloud.colors() / 255.0
        _, obox, n3 = _open3d_pipeline(o3d, xyz, rgb)
        print(f"open3d object {n3} points, oriented box extent {np.round(np.sort(obox.extent)[::-1], 4)}")
        om, ob, oc = _median_ms(lambda: _open3d_pipeline(o3d, xyz, rgb), args.open3d_repeats)
        print(f"open3d pipeline: median {om:.1f} ms, fastest {ob:.1f} ms, median CPU {oc:.1f} ms "
              f"over {args.open3d_repeats} runs")
        print(f"speed-up: wall median / median {om / med:.1f}x, fastest / fastest {ob / best:.1f}x, "
              f"CPU median / median {oc / cpu:.1f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
