"""Perception: organized coloured point clouds -> object of attention -> 43-D goal keyframe.

Knows no simulator: any organized cloud (simulated or from a real RGB-D camera) works.
Pipeline: table plane (:mod:`.table`) -> segments above it (:mod:`.segment`) ->
object of attention (:func:`perceive`) -> upright box (:mod:`.box`) -> 43 features
(:mod:`.features`, :mod:`.normals`); whole demonstrations in :mod:`.sequence`;
PCD / PLY files in :mod:`.pcd` / :mod:`.ply`.
"""

from keylfd.errors import ObjectNotFound
from keylfd.perception.box import UprightBox, min_area_rectangle, upright_box
from keylfd.perception.cloud import PointCloud
from keylfd.perception.features import FEATURE_NAMES, darboux_angles, histogram_of, surface_histogram
from keylfd.perception.normals import NormalPlanes, grid_normals, normal_planes
from keylfd.perception.pcd import read_pcd, write_pcd
from keylfd.perception.percept import Percept, PerceptionParams, describe, perceive
from keylfd.perception.ply import read_ply, write_ply
from keylfd.perception.segment import SegmentParams, Segmentation, segment_objects
from keylfd.perception.sequence import (
    GoalSequence,
    UsableSequences,
    goal_sequence,
    relative_features,
    usable_sequences,
)
from keylfd.perception.table import TablePlane, fit_table

__all__ = [
    "FEATURE_NAMES",
    "GoalSequence",
    "NormalPlanes",
    "ObjectNotFound",
    "Percept",
    "PerceptionParams",
    "PointCloud",
    "SegmentParams",
    "Segmentation",
    "TablePlane",
    "UprightBox",
    "UsableSequences",
    "darboux_angles",
    "describe",
    "fit_table",
    "goal_sequence",
    "grid_normals",
    "histogram_of",
    "relative_features",
    "normal_planes",
    "min_area_rectangle",
    "perceive",
    "read_pcd",
    "read_ply",
    "segment_objects",
    "surface_histogram",
    "upright_box",
    "usable_sequences",
    "write_pcd",
    "write_ply",
]
