"""Goal keyframes of whole demonstrations (Sec. 5.1 of the paper).

For one demonstration's keyframe clouds, the object is tracked from keyframe
to keyframe (each keyframe picks the candidate nearest to the previous box and
resolves a square's yaw with the previous yaw), and its box centroid and yaw
are re-expressed in the frame of the object's box at the first keyframe, so a
sequence's first centroid and yaw are 0, 0, 0, 0.  That first box pose is the
object frame of the demonstration's action keyframes.

Occlusion: each keyframe's ``visible_fraction`` is its point count over the
most points seen at an earlier keyframe of the demonstration (the unoccluded
object; comparing with only the previous keyframe would call a lasting
occlusion "fully visible").  Below ``min_visible`` -- or when the object cannot
be found at all -- the keyframe is unusable and ObjectNotFound names it.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from keylfd.errors import DataError, KeylfdError, ObjectNotFound
from keylfd.perception.cloud import PointCloud
from keylfd.perception.features import CENTROID, YAW
from keylfd.perception.percept import Percept, PerceptionParams, perceive
from keylfd.execution.poses import robot_to_object, rotation

logger = logging.getLogger(__name__)


@dataclass(frozen=True, eq=False)
class GoalSequence:
    """Goal keyframes of one demonstration.

    Attributes
    ----------
    features : array, shape (K, 43)
        Per keyframe, FEATURE_NAMES order; centroid_x/y/z and yaw relative to the first keyframe's box.
    percepts : tuple of Percept, length K
        Per keyframe, in the cloud's frame (raw object points included).
    object_pose : array, shape (7,)
        x, y, z, qw, qx, qy, qz of the first keyframe's box: the demonstration's object frame.
    visible_fraction : array, shape (K,)
    """

    features: np.ndarray
    percepts: tuple[Percept, ...]
    object_pose: np.ndarray
    visible_fraction: np.ndarray


@dataclass(frozen=True, eq=False)
class UsableSequences:
    """Result of :func:`usable_sequences`.

    Attributes
    ----------
    sequences : tuple of GoalSequence
        The usable demonstrations, in input order.
    kept : tuple of int
        Their indices among the input demonstrations.
    excluded : dict of int -> str
        Index of each excluded demonstration -> the reason.
    """

    sequences: tuple[GoalSequence, ...]
    kept: tuple[int, ...]
    excluded: dict[int, str] = field(default_factory=dict)


def relative_features(features: np.ndarray, box_poses: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """Features with the box centroid and yaw expressed relative to ``origin`` (paper Sec. 5.1).

    Parameters
    ----------
    features : array, shape (43,) or (K, 43)
        Feature vectors as :func:`perceive` gives them (centroid and yaw in the cloud's frame).
    box_poses : array, shape (7,) or (K, 7)
        The boxes they were computed from.
    origin : array, shape (7,)
        The reference box: the object's box at the demonstration's (or execution's) first keyframe.
    """
    out = np.array(features, dtype=np.float64, copy=True)
    rel = robot_to_object(origin, np.asarray(box_poses, dtype=np.float64))
    out[..., CENTROID] = rel[..., :3]
    r = rotation(rel).as_matrix()
    out[..., YAW] = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    return out


def goal_sequence(
    clouds: Sequence[PointCloud],
    near: np.ndarray | None = None,
    *,
    roi: tuple[np.ndarray, np.ndarray] | None = None,
    min_visible: float = 0.3,
    ignore: Sequence[np.ndarray | None] | None = None,
    params: PerceptionParams = PerceptionParams(),
) -> GoalSequence:
    """Perceive the object at every keyframe of one demonstration.

    Parameters
    ----------
    clouds : sequence of PointCloud, length K >= 1
        The demonstration's keyframe clouds, in order, all in the same frame.
    near : array, shape (3,) or (7,), optional
        Where the object is at the first keyframe (else: the largest candidate in ``roi``).
    roi : (lo, hi), optional
        Region of interest for the first keyframe (see :func:`perceive`).
    min_visible : float
        Smallest usable visible fraction.
    ignore : sequence of bool masks (or None), length K, optional
        Per keyframe, pixels never taken for the object (see :func:`perceive`).

    Raises
    ------
    ObjectNotFound
        Naming the keyframe (1-based) whose object is missing or implausibly small.
    """
    clouds = list(clouds)
    if not clouds:
        raise DataError("goal_sequence: clouds: expected at least one keyframe cloud, got none")
    masks = [None] * len(clouds) if ignore is None else list(ignore)
    if len(masks) != len(clouds):
        raise DataError(
            f"goal_sequence: ignore: expected {len(clouds)} masks (one per cloud), got {len(masks)}")
    percepts: list[Percept] = []
    most = 0
    for k, cloud in enumerate(clouds):
        where = f"keyframe {k + 1} of {len(clouds)}"
        prev = percepts[-1] if percepts else None
        try:
            p = perceive(
                cloud,
                near if prev is None else prev.box_pose[:3],
                roi=roi if prev is None else None,
                reference_yaw=None if prev is None else prev.yaw,
                expected_points=most or None,
                ignore=masks[k],
                params=params,
            )
        except ObjectNotFound as err:
            raise ObjectNotFound(f"{where}: {err}") from None
        except DataError as err:
            raise DataError(f"{where}: {err}") from None
        if p.visible_fraction < min_visible:
            raise ObjectNotFound(
                f"{where}: object implausibly small or occluded: {p.n_points} points, "
                f"{p.visible_fraction:.0%} of the {most} seen before (need {min_visible:.0%})"
            )
        most = max(most, p.n_points)
        percepts.append(p)
    origin = percepts[0].box_pose
    features = relative_features(np.stack([p.features for p in percepts]),
                                 np.stack([p.box_pose for p in percepts]), origin)
    features[0, CENTROID], features[0, YAW] = 0.0, 0.0  # exactly, not up to round-off
    visible = np.array([p.visible_fraction for p in percepts])
    return GoalSequence(features, tuple(percepts), origin.copy(), visible)


def usable_sequences(
    demonstrations: Sequence[Sequence[PointCloud]],
    near: np.ndarray | None = None,
    **kwargs,
) -> UsableSequences:
    """Goal sequences of several demonstrations, leaving out (and logging) any with an unusable keyframe.

    Parameters
    ----------
    demonstrations : sequence of sequences of PointCloud
        Each demonstration's keyframe clouds.
    near : array, optional
        Passed to :func:`goal_sequence` for each demonstration.
    **kwargs
        Further :func:`goal_sequence` arguments (``roi``, ``min_visible``, ``params``); no per-keyframe
        ``ignore``.
    """
    seqs, kept, excluded = [], [], {}
    for i, clouds in enumerate(demonstrations):
        try:
            seqs.append(goal_sequence(clouds, near, **kwargs))
            kept.append(i)
        except KeylfdError as err:
            excluded[i] = str(err)
            logger.warning("demonstration %d excluded: %s", i, err)
    return UsableSequences(tuple(seqs), tuple(kept), excluded)
