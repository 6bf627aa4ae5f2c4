"""Perception: organized coloured point clouds -> object of attention -> 43-D goal keyframe.

Knows no simulator: any organized cloud (simulated or from a real RGB-D camera) works.
"""

from keylfd.perception.cloud import PointCloud

__all__ = ["PointCloud"]
