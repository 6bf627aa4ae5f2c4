"""Goal sequences: features relative to the first box, tracking, occlusion and excluded demonstrations."""

from __future__ import annotations

import logging

import numpy as np
import pytest
from raycast import Box, cloud_of, solid_box

from keylfd.errors import DataError
from keylfd.perception import ObjectNotFound, goal_sequence, usable_sequences
from keylfd.perception.features import CENTROID, YAW

SIZE = (0.22, 0.14, 0.1)
# Hand-like slab over part of the box, reaching out of the view like an arm.
ARM = Box((1.0, 0.0, 0.3), (0.8, 0.1, 0.04), 0.0, (60, 60, 60))


def _moves():
    """Three keyframes of a box pushed and turned on the table: (x, y, yaw) each."""
    return [(0.55, 0.0, 0.2), (0.60, 0.05, 0.5), (0.52, 0.08, -0.3)]


def test_centroid_and_yaw_relative_to_the_first_box():
    clouds = [cloud_of(solid_box(x, y, SIZE, yaw), seed=i) for i, (x, y, yaw) in enumerate(_moves())]
    seq = goal_sequence(clouds)
    assert seq.features.shape == (3, 43)
    np.testing.assert_array_equal(seq.features[0, [4, 5, 6, 7]], 0.0)
    x0, y0, yaw0 = _moves()[0]
    np.testing.assert_allclose(seq.object_pose[:3], [x0, y0, SIZE[2] / 2], atol=0.005)
    for k, (x, y, yaw) in enumerate(_moves()[1:], start=1):
        c, s = np.cos(yaw0), np.sin(yaw0)
        dx, dy = x - x0, y - y0
        np.testing.assert_allclose(seq.features[k, CENTROID], [c * dx + s * dy, -s * dx + c * dy, 0.0],
                                   atol=0.005)
        assert abs(np.degrees(seq.features[k, YAW] - (yaw - yaw0))) < 2
        # Box features that do not depend on the pose are those of the cloud-frame percept.
        np.testing.assert_array_equal(seq.features[k, 8:], seq.percepts[k].features[8:])
    np.testing.assert_array_equal(seq.visible_fraction,
                                  [1.0, pytest.approx(1.0, abs=0.1), pytest.approx(1.0, abs=0.1)])


def test_square_yaw_does_not_flip_between_keyframes():
    square = (0.16, 0.16, 0.08)
    yaws = np.radians([40.0, 44.0, 48.0, 52.0])  # crosses the 45-degree ambiguity
    seq = goal_sequence([cloud_of(solid_box(0.55, 0.0, square, a), seed=i) for i, a in enumerate(yaws)])
    np.testing.assert_allclose(np.degrees(seq.features[:, YAW]), np.degrees(yaws - yaws[0]), atol=2)


def test_tracking_follows_the_object_not_a_bigger_one():
    big = solid_box(0.35, -0.25, (0.3, 0.25, 0.05), 0.0, color=(30, 160, 30))
    small = [(0.7, 0.1, 0.0), (0.68, 0.12, 0.1)]
    clouds = [cloud_of(big + solid_box(x, y, (0.1, 0.08, 0.06), a)) for x, y, a in small]
    seq = goal_sequence(clouds, near=np.array([0.7, 0.1, 0.03]))
    for p, (x, y, _) in zip(seq.percepts, small):
        np.testing.assert_allclose(p.box_pose[:2], [x, y], atol=0.005)


def test_partial_occlusion_is_flagged_and_full_occlusion_names_the_keyframe():
    box = solid_box(0.55, 0.0, SIZE, 0.0)
    seq = goal_sequence([cloud_of(box), cloud_of(box + [ARM])])
    assert seq.visible_fraction[0] == 1.0
    assert 0.3 < seq.visible_fraction[1] < 0.9
    assert seq.percepts[1].visible_fraction == seq.visible_fraction[1]
    cover = Box((0.9, 0.0, 0.3), (0.9, 0.5, 0.04), 0.0, (60, 60, 60))  # hides the whole box
    with pytest.raises(ObjectNotFound, match="keyframe 2 of 3"):
        goal_sequence([cloud_of(box), cloud_of(box + [cover]), cloud_of(box)])
    tiny = Box((0.895, 0.0, 0.3), (0.81, 0.5, 0.04), 0.0, (60, 60, 60))  # leaves a sliver of box
    with pytest.raises(ObjectNotFound, match="keyframe 2 of 2.*implausibly small"):
        goal_sequence([cloud_of(box), cloud_of(box + [tiny])])


def test_usable_sequences_exclude_and_log_unusable_demonstrations(caplog):
    box = solid_box(0.55, 0.0, SIZE, 0.0)
    cover = Box((0.9, 0.0, 0.3), (0.9, 0.5, 0.04), 0.0, (60, 60, 60))
    demos = [[cloud_of(box), cloud_of(box)], [cloud_of(box), cloud_of(box + [cover])], [], [cloud_of(box)]]
    with caplog.at_level(logging.WARNING, logger="keylfd.perception.sequence"):
        result = usable_sequences(demos)
    assert result.kept == (0, 3)
    assert len(result.sequences) == 2
    assert set(result.excluded) == {1, 2}
    assert "keyframe 2 of 2" in result.excluded[1]
    assert "demonstration 1 excluded" in caplog.text and "demonstration 2 excluded" in caplog.text
    assert all(np.isfinite(s.features).all() for s in result.sequences)


def test_empty_sequence_is_a_data_error():
    with pytest.raises(DataError, match="at least one"):
        goal_sequence([])


def test_ignore_masks_must_match_the_clouds():
    cloud = cloud_of(solid_box(0.55, 0.0, SIZE, 0.0))
    with pytest.raises(DataError, match="ignore"):
        goal_sequence([cloud, cloud], ignore=[None])
    seq = goal_sequence([cloud], ignore=[np.zeros(cloud.shape, dtype=bool)])
    assert seq.features.shape == (1, 43)
