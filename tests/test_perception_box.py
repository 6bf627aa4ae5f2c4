"""Upright box: rotating calipers vs brute force, true size/yaw/centre from one overhead view."""

from __future__ import annotations

import numpy as np
import pytest
from raycast import Box, cloud_of, solid_box
from scipy.spatial.transform import Rotation

from keylfd.perception import min_area_rectangle, perceive, upright_box
from keylfd.perception.box import sampling_shortfall, wrap_half_turn, wrap_turn


def _brute_force_rectangle(xy: np.ndarray) -> tuple[float, float]:
    """Smallest-area bounding rectangle over a fine grid of directions: (area, angle of its long side)."""
    best = (np.inf, 0.0)
    for a in np.linspace(-np.pi / 2, np.pi / 2, 18001, endpoint=False):
        d = np.array([np.cos(a), np.sin(a)])
        p = np.array([-d[1], d[0]])
        ea, eb = np.ptp(xy @ d), np.ptp(xy @ p)
        if ea * eb < best[0]:
            best = (ea * eb, a if ea >= eb else float(wrap_half_turn(a + np.pi / 2)))
    return best


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_rotating_calipers_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    xy = rng.normal(size=(300, 2)) * [0.2, 0.05]
    xy = xy @ Rotation.from_euler("z", rng.uniform(-3, 3)).as_matrix()[:2, :2]
    _, length, width, angle = min_area_rectangle(xy)
    area, brute_angle = _brute_force_rectangle(xy)
    assert length * width == pytest.approx(area, rel=1e-4)
    assert abs(wrap_half_turn(angle - brute_angle)) < 1e-3
    assert -np.pi / 2 <= angle < np.pi / 2 and length >= width


def test_sampling_shortfall_matches_a_simulated_lattice():
    rng = np.random.default_rng(0)
    spacing, edge = 0.004, 0.2
    assert sampling_shortfall(edge, 0.0, spacing) == pytest.approx(spacing)
    for angle in (0.0, np.pi / 4, np.arctan(0.5), 0.3):
        # Monte Carlo: a lattice at a random offset; hull width of the samples inside a strip of known width.
        width, shortfalls = 0.1, []
        d, p = np.array([np.cos(angle), np.sin(angle)]), np.array([-np.sin(angle), np.cos(angle)])
        k = np.arange(-60, 61) * spacing
        grid = np.stack(np.meshgrid(k, k), -1).reshape(-1, 2)
        for _ in range(200):
            pts = grid + rng.uniform(0, spacing, 2)
            a, b = pts @ d, pts @ p
            inside = (np.abs(a) <= edge / 2) & (np.abs(b) <= width / 2)
            shortfalls.append(width - np.ptp(b[inside]))
        assert sampling_shortfall(edge, angle, spacing) == pytest.approx(np.mean(shortfalls),
                                                                         abs=0.25 * spacing)


# (x, y, yaw) placements on the table; sizes are true sizes of the rendered box.
PLACES = [(0.55, 0.0, 0.0), (0.62, 0.08, 0.35), (0.45, -0.1, -1.1), (0.7, 0.12, 1.45), (0.5, 0.05, 0.785)]


@pytest.mark.parametrize("x, y, yaw", PLACES)
def test_recovers_true_box_from_one_overhead_view(x, y, yaw):
    size = (0.24, 0.15, 0.1)
    p = perceive(cloud_of(solid_box(x, y, size, yaw), 320, 240, seed=int(10 * x)))
    np.testing.assert_allclose(p.box_size, size, atol=0.005)
    assert abs(np.degrees(wrap_half_turn(p.yaw - yaw))) < 2.0
    np.testing.assert_allclose(p.box_pose[:3], [x, y, size[2] / 2], atol=0.005)
    assert -np.pi / 2 <= p.yaw < np.pi / 2
    rot = Rotation.from_quat(p.box_pose[3:], scalar_first=True).as_matrix()
    np.testing.assert_allclose(rot[:, 2], p.table.normal, atol=1e-9)  # z-axis = table normal
    assert abs(np.arctan2(rot[1, 0], rot[0, 0]) - p.yaw) < 1e-4  # x-axis along the longer side (table ~ z-up)


def test_a_pca_box_of_the_visible_surface_would_be_wrong():
    """Why the upright box: the visible points of a box span only its top, not its height."""
    p = perceive(cloud_of(solid_box(0.55, 0.0, (0.2, 0.12, 0.15), 0.3)))
    centred = p.points - p.points.mean(axis=0)
    _, s, vt = np.linalg.svd(centred, full_matrices=False)
    pca_extent = np.ptp(centred @ vt.T, axis=0)
    assert pca_extent.min() < 0.05  # the third PCA side is a few cm (mostly noise), not 0.15
    assert p.box_size[2] == pytest.approx(0.15, abs=0.005)


def test_square_yaw_follows_the_reference():
    size = (0.16, 0.16, 0.08)
    cloud = cloud_of(solid_box(0.55, 0.0, size, np.radians(40)))
    free = perceive(cloud)
    assert -np.pi / 4 <= free.yaw < np.pi / 4  # without reference: the yaw closest to 0
    assert abs(np.degrees(free.yaw) - 40) < 2
    steered = perceive(cloud, reference_yaw=np.radians(-60))
    assert abs(np.degrees(steered.yaw) + 50) < 2  # the same square, described by the other side


def _box_with_open_lid(x: float, y: float, yaw: float) -> list[Box]:
    """A closed 0.2 x 0.2 x 0.1 box at yaw ``yaw``, its lid standing up on its hinge along the -x edge."""
    c, s = np.cos(yaw), np.sin(yaw)
    back = (x - c * 0.105, y - s * 0.105)  # just behind the -x wall, as a hinged lid leaning back
    return solid_box(x, y, (0.2, 0.2, 0.1), yaw) + [
        Box((back[0], back[1], 0.1 + 0.1), (0.008, 0.2, 0.2), yaw, color=(40, 60, 200))]


@pytest.mark.parametrize("yaw_deg", [-170.0, -100.0, -30.0, 10.0, 55.0, 95.0, 150.0])
def test_an_attached_part_resolves_the_square_frame(yaw_deg):
    """The lid standing behind a square box is not the object, and the box's x-axis points away from it."""
    yaw = np.radians(yaw_deg)
    p = perceive(cloud_of(_box_with_open_lid(0.55, 0.0, yaw)))
    np.testing.assert_allclose(p.box_pose[:2], [0.55, 0.0], atol=0.006)  # the box, not the (bigger) lid
    assert p.box_size[2] == pytest.approx(0.1, abs=0.006)
    # the full-circle frame, not one of its quarter turns
    assert abs(np.degrees(wrap_turn(p.yaw - yaw))) < 2.0


def test_symmetric_frames_by_continuity_then_cue_then_nearest_zero():
    from keylfd.perception.table import TablePlane

    table = TablePlane(np.array([0.0, 0.0, 1.0]), 0.0, np.eye(3)[:2], 1.0)
    rng = np.random.default_rng(0)
    # An oblong footprint 0.3 x 0.1 along 160 deg: its frames are 160 deg and -20 deg.
    a = np.radians(160.0)
    local = rng.uniform([-0.15, -0.05, 0.0], [0.15, 0.05, 0.1], size=(2000, 3))
    pts = local @ np.array([[np.cos(a), np.sin(a), 0], [-np.sin(a), np.cos(a), 0], [0, 0, 1]])
    pts += [0.5, 0.1, 0.0]

    def yaw(**kw):
        return np.degrees(upright_box(pts, table, **kw).yaw)

    assert yaw() == pytest.approx(-20.0, abs=1.0)  # nothing to go by: the frame nearest yaw 0
    # continuity on the full circle
    assert yaw(reference_yaw=np.radians(175.0)) == pytest.approx(160.0, abs=1.0)
    behind = np.array([0.5, 0.1, 0.05]) + 0.3 * np.array([np.cos(a), np.sin(a), 0.0])  # a part on the +x side
    assert yaw(away_from=behind) == pytest.approx(-20.0, abs=1.0)
    assert yaw(away_from=2 * np.array([0.5, 0.1, 0.05]) - behind) == pytest.approx(160.0, abs=1.0)
    # continuity first
    assert yaw(reference_yaw=np.radians(150.0), away_from=behind) == pytest.approx(160.0, abs=1.0)
