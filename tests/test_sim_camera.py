"""Overhead RGB-D camera: intrinsics, metric depth, cloud geometry, seeded noise."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # headless rendering; must precede the first mujoco import

import numpy as np  # noqa: E402
import pytest  # noqa: E402

pytest.importorskip("mujoco", reason="the sim extra (mujoco, mink) is not installed")

import mujoco  # noqa: E402

from keylfd.sim import layout  # noqa: E402
from keylfd.sim.camera import DepthNoise, intrinsics_from_fovy  # noqa: E402
from keylfd.sim.scene import EmptyScene  # noqa: E402
from keylfd.sim.world import World  # noqa: E402

BOX_CENTRE = np.array([0.60, 0.10])
BOX_HALF = np.array([0.06, 0.04, 0.05])


class BoxScene(EmptyScene):
    """A fixed box of known size standing on the table."""

    name = "test_box"

    def build(self, spec, hand, rng):
        spec.worldbody.add_geom(
            name="test_box", type=mujoco.mjtGeom.mjGEOM_BOX, size=BOX_HALF,
            pos=[*BOX_CENTRE, layout.TABLE_TOP_Z + BOX_HALF[2]], rgba=[0.2, 0.4, 0.8, 1],
        )


@pytest.fixture(scope="module")
def box_world():
    w = World(BoxScene(), seed=3)
    yield w
    w.close()


def test_intrinsics_match_the_xtion_field_of_view(box_world):
    cap = box_world.capture()
    k = cap.intrinsics
    h, w = cap.depth.shape
    assert (w, h) == (layout.IMAGE_WIDTH, layout.IMAGE_HEIGHT)
    assert cap.rgb.shape == (h, w, 3) and cap.rgb.dtype == np.uint8
    fovy = np.degrees(2 * np.arctan((h / 2) / k[1, 1]))
    fovx = np.degrees(2 * np.arctan((w / 2) / k[0, 0]))
    assert fovy == pytest.approx(45.0, abs=1e-9) and fovx == pytest.approx(58.0, abs=0.5)
    np.testing.assert_allclose(k, intrinsics_from_fovy(w, h, 45.0))


def test_rendered_depth_is_distance_along_the_optical_axis(box_world):
    _, depth = box_world.camera.render()
    cap = box_world.capture()
    cam = cap.camera_pose
    # OpenCV axes: z forward = straight down, camera 1.2 m above the table.
    np.testing.assert_allclose(cam[:3, 2], [0, 0, -1], atol=1e-9)
    np.testing.assert_allclose(cam[:3, 3], layout.CAMERA_POSITION, atol=1e-9)
    k = cap.intrinsics
    # Table pixels at the image border: a Euclidean-distance depth would be 1.2 / cos(angle) > 1.3 m there.
    u, v = np.array([60, 580, 60, 580]), np.array([30, 30, 380, 380])
    expected = layout.CAMERA_POSITION[2] - layout.TABLE_TOP_Z
    np.testing.assert_allclose(depth[v, u], expected, atol=1e-4)
    ray = np.hypot((u - k[0, 2]) / k[0, 0], (v - k[1, 2]) / k[1, 1])
    assert np.all(np.sqrt(1 + ray**2) * expected > expected + 0.05)


def _inside(xyz, centre, half, margin):
    inside_x = np.abs(xyz[..., 0] - centre[0]) < half[0] - margin
    return inside_x & (np.abs(xyz[..., 1] - centre[1]) < half[1] - margin)


def test_cloud_puts_table_and_box_top_at_their_heights(box_world):
    cap = box_world.capture()
    xyz = cap.cloud.xyz
    assert cap.cloud.frame == "world"
    valid = cap.cloud.valid
    on_box = _inside(xyz, BOX_CENTRE, BOX_HALF, 0.01) & valid
    table_area = (
        _inside(xyz, layout.TABLE_CENTRE_XY, layout.TABLE_HALF_XY, 0.05)
        & ~_inside(xyz, BOX_CENTRE, BOX_HALF, -0.05)
        & (xyz[..., 0] > 0.42)  # in front of the arm (hand at x = 0.31), which hides the near edge
        & valid
    )
    assert on_box.sum() > 500 and table_area.sum() > 50_000
    z_table = xyz[table_area, 2]
    z_box = xyz[on_box, 2]
    sigma = 1.5e-3 * 1.2**2
    assert abs(np.mean(z_table) - layout.TABLE_TOP_Z) < 3e-4
    assert np.std(z_table) == pytest.approx(sigma, rel=0.15)
    assert abs(np.mean(z_box) - (layout.TABLE_TOP_Z + 2 * BOX_HALF[2])) < 1e-3
    assert np.std(z_box) == pytest.approx(1.5e-3 * (1.2 - 2 * BOX_HALF[2]) ** 2, rel=0.2)


def test_depth_edges_and_dropouts_are_missing(box_world):
    cap = box_world.capture()
    k, pose = cap.intrinsics, cap.camera_pose
    # Project the box's top-face corners into the image: the box outline is a depth edge.
    corner = np.array([BOX_CENTRE[0] + BOX_HALF[0], BOX_CENTRE[1], 2 * BOX_HALF[2]])
    cam = pose[:3, :3].T @ (corner - pose[:3, 3])
    u, v = k[0, 0] * cam[0] / cam[2] + k[0, 2], k[1, 1] * cam[1] / cam[2] + k[1, 2]
    ui, vi = int(round(u)), int(round(v))
    assert np.isnan(cap.depth[vi - 1 : vi + 2, ui - 1 : ui + 2]).mean() > 0.5
    # Away from edges only the random dropouts are missing (about 0.3 %).
    flat = cap.depth[50:150, 100:500]
    assert 0.0005 < np.isnan(flat).mean() < 0.01


def test_same_seed_same_noise_and_reset_replays_it():
    a, b, c = World(BoxScene(), seed=5), World(BoxScene(), seed=5), World(BoxScene(), seed=6)
    da, db, dc = (w.capture().depth for w in (a, b, c))
    np.testing.assert_array_equal(da, db)
    assert np.nanmax(np.abs(da - dc)) > 1e-3
    second = a.capture().depth
    assert not np.array_equal(da, second, equal_nan=True)  # noise is fresh per frame...
    a.reset()
    np.testing.assert_array_equal(a.capture().depth, da)  # ...and replays after a reset
    for w in (a, b, c):
        w.close()


def test_noise_model_statistics():
    rng = np.random.default_rng(0)
    depth = np.full((200, 200), 2.0)
    depth[:, 100:] = 1.0
    out = DepthNoise(dropout=0.0).apply(depth, 579.4, rng)
    # Left half 2 m, right half 1 m: sigma scales with z^2, the step between them is dropped.
    assert np.nanstd(out[:, :90]) == pytest.approx(1.5e-3 * 4, rel=0.05)
    assert np.nanstd(out[:, 110:]) == pytest.approx(1.5e-3 * 1, rel=0.05)
    assert np.isnan(out[:, 99:101]).all() and not np.isnan(out[:, :98]).any()
    q = DepthNoise(sigma_per_m2=0.0, dropout=0.0, quantize=True).apply(depth, 579.4, rng)
    step = 1.0**2 / (579.4 * 0.075) * 0.125
    assert abs(q[0, 150] - 1.0) <= step / 2 + 1e-9


def test_self_mask_is_exactly_the_robots_pixels(box_world):
    """The mask marks robot geoms only: where it is set the rendered point is not the box or the table."""
    cap = box_world.capture()
    mask = cap.cloud.self_mask
    assert mask is not None and mask.dtype == bool and mask.shape == cap.cloud.shape
    assert mask.any()
    xyz = cap.cloud.xyz
    on_box = (np.abs(xyz[..., 0] - BOX_CENTRE[0]) < BOX_HALF[0] - 0.005) & \
        (np.abs(xyz[..., 1] - BOX_CENTRE[1]) < BOX_HALF[1] - 0.005) & \
        (np.abs(xyz[..., 2] - (layout.TABLE_TOP_Z + 2 * BOX_HALF[2])) < 0.005)
    assert on_box.any() and not (mask & on_box).any()
    # Robot pixels stand above the table (the arm's links), never on it.
    z = xyz[mask][:, 2]
    z = z[np.isfinite(z)]
    assert z.size and np.median(z) > layout.TABLE_TOP_Z + 0.05


def test_pour_cup_is_part_of_the_hand_in_the_self_mask():
    from keylfd.sim.scenes import make_scene

    w = World(make_scene("pour", 1, seed=0), seed=0)
    try:
        names = {w.model.body(int(w.model.geom_bodyid[g])).name for g in w.robot_geoms}
        assert {"hand", "cup", "link0"} <= names
        assert "bowl" not in names and not any(n.startswith("bean") for n in names)
    finally:
        w.close()


# -- exposure: no object renders saturated, colours do not follow the room's brightness -------------

#: Bodies of each default scene's object of attention (with everything hanging from them, e.g. the lid).
_OBJECT_BODIES = {"touch": ("block0", "block1"), "close_box": ("box",), "pour": ("bowl",)}


def _object_pixels(world, names) -> np.ndarray:
    """Pixels (H, W) bool showing the object's geoms, from the renderer's segmentation (ground truth)."""
    m = world.model
    ids = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in names]
    geoms = [g for g in range(m.ngeom) if int(m.body_rootid[m.geom_bodyid[g]]) in ids]
    return world.camera.geom_pixels(geoms)


def _scale_lights(world, factor: float) -> None:
    m = world.model
    for arr in (m.light_diffuse, m.light_ambient, m.light_specular):
        arr *= factor
    hl = m.vis.headlight
    for arr in (hl.ambient, hl.diffuse, hl.specular):
        arr *= factor


@pytest.mark.parametrize("skill", ["touch", "close_box", "pour"])
def test_no_object_renders_saturated_at_any_pose(skill):
    """At most 1 % of the object's pixels have a channel at 255 (the white bowl at pose 2 was flat white)."""
    from keylfd.sim.scenes import make_scene

    for pose in (1, 2, 3):
        w = World(make_scene(skill, pose, seed=pose), seed=pose)
        try:
            rgb, _ = w.camera.render()
            obj = _object_pixels(w, _OBJECT_BODIES[skill])
            assert obj.sum() > 300, (skill, pose)
            saturated = (rgb[obj] == 255).any(axis=1).mean()
            assert saturated <= 0.01, f"{skill} pose {pose}: {saturated:.1%} of the object's pixels saturated"
        finally:
            w.close()


def test_exposure_undoes_a_uniform_change_of_brightness():
    from keylfd.sim.camera import Exposure

    rng = np.random.default_rng(0)
    # Greys: luminance = value.
    base = np.repeat(rng.integers(20, 160, (60, 80, 1)), 3, axis=2).astype(np.uint8)
    e = Exposure()
    out = e.apply(base)
    lum = out.astype(float) @ [0.299, 0.587, 0.114]
    assert np.median(lum[::2, ::2]) == pytest.approx(e.target, abs=1.0)
    dim = np.rint(base * 0.7).astype(np.uint8)
    # The same image at 70 % comes back to within the 8-bit rounding, 0.5 * gain + 0.5 per pixel
    # (+ the median's).
    assert np.abs(e.apply(dim).astype(float) - out).max() <= 0.5 * e.gain(dim) + 0.5 + 2.0
    assert e.gain(np.zeros((4, 4, 3), np.uint8)) == e.max_gain
    x = np.linspace(0.0, 480.0, 1001, dtype=np.float32)
    y = e.tone(x)
    assert np.all(np.diff(y) > 0) and np.array_equal(y[x <= e.knee], x[x <= e.knee])
    assert y[-1] < 254.5, "highlights roll off: rounded to white only above ~1.9 x 255"


@pytest.mark.parametrize("skill", ["touch", "close_box", "pour"])
def test_colour_features_hardly_change_with_thirty_percent_more_or_less_light(skill):
    """Mean object colour (perception's features 0-2) moves by <= 2.5 of 255 with every light at 0.7 or 1.3.

    Why 2.5: MuJoCo renders linearly and nothing clips in the render (the lights leave headroom), so the
    auto-exposure's gain undoes the change exactly up to rounding -- the 8-bit render (0.5 of a unit times
    the gain, ~1.4 / 0.7 = 2 at 70 % light, then compressed by the tone curve's slope <= 1) plus the exposed
    image's rounding (0.5), and the metered median's own rounding (0.5 of ~118, i.e. 0.4 % of a colour of up
    to ~235: 1.0); the mean over hundreds of pixels averages the first two down, leaving about the median's
    1.0.

    The features are computed (:func:`keylfd.perception.percept.describe`) on the object's pixels from the
    simulator's segmentation, so that only the colours can differ; and perception's own segmentation finds
    the same pixels under the three lights (its colour thresholds see the same exposed image).
    """
    from keylfd.perception import perceive
    from keylfd.perception import fit_table
    from keylfd.perception.percept import describe
    from keylfd.sim.scenes import make_scene

    w = World(make_scene(skill, 2, seed=2), seed=2)
    try:
        feats, found = [], []
        for factor in (1.0, 0.7, 1.3 / 0.7):  # default, 0.7 and 1.3 times the default light
            _scale_lights(w, factor)
            w.camera.reseed(w.seed)  # the same depth noise: only the light differs
            w.camera.unlock_exposure()  # a new warm-up under the new light (World.reset does this)
            cloud = w.capture().cloud
            obj = _object_pixels(w, _OBJECT_BODIES[skill]) & np.isfinite(cloud.xyz[..., 2])
            table = fit_table(cloud.xyz, cloud.viewpoint, random_state=0)
            feats.append(describe(cloud, np.flatnonzero(obj.ravel()), table).features)
            found.append(perceive(cloud, near=w.object_pose()[:3]).indices)
        for f in feats[1:]:
            np.testing.assert_allclose(f[:3], feats[0][:3], atol=2.5)
            np.testing.assert_allclose(f[3:], feats[0][3:], atol=1e-9)  # geometry: the same points
        for idx in found[1:]:
            assert len(np.setxor1d(idx, found[0])) <= 0.01 * len(found[0])
    finally:
        w.close()


def test_the_exposure_is_held_per_scene_an_unchanged_object_keeps_its_colour():
    """Metered at the scene's first frame and held until reset: with the arm over the table and the teacher
    leaning in beside the box (covering a third of the view), the box's pixels that stay in view are the same
    bytes, and none saturates; metered per frame (``lock=False``, the camera before issue 19) the same pixels
    move by tens of levels, since the metered median falls on the sleeve.  A reset meters again: with the
    lights at 70 % the held gain darkens the image, the next scene's gain brings it back."""
    from keylfd.sim.camera import Exposure, OverheadCamera
    from keylfd.sim.scenes import make_scene
    from keylfd.sim.scenes.teacher_hand import WithTeacherHand
    from keylfd.sim.world import CAMERA_NAME

    w = World(WithTeacherHand(make_scene("close_box", 1, seed=1)), seed=1)
    per_frame = OverheadCamera(w.handle, CAMERA_NAME, exposure=Exposure(lock=False))
    try:
        box = _object_pixels(w, _OBJECT_BODIES["close_box"])
        held, metered = w.camera.render()[0], per_frame.render()[0]
        gain = w.camera.gain
        assert gain is not None and per_frame.gain is None
        np.testing.assert_array_equal(held, metered)  # the same first frame
        obj = w.object_pose()
        w.move_to(np.concatenate([obj[:3] + [0.1, -0.1, 0.45], w.ee_pose()[3:]]))  # high above the open lid
        w.scene.place_body(w, obj[:3] + [-0.2, 0.4, 0.35])
        still = box & _object_pixels(w, _OBJECT_BODIES["close_box"])
        assert still.sum() > 0.5 * box.sum()
        now, now_metered = w.camera.render()[0], per_frame.render()[0]
        assert w.camera.gain == gain
        np.testing.assert_array_equal(now[still], held[still])
        assert not (now[still] == 255).any()
        luma = np.array([0.299, 0.587, 0.114])
        assert (np.abs(now_metered[still].astype(float) - metered[still]) @ luma).mean() > 10.0

        _scale_lights(w, 0.7)
        dim = w.camera.render()[0]
        assert (held[box].astype(float) - dim[box]).mean() > 5.0, "the held gain does not follow the light"
        w.reset()
        again = w.camera.render()[0]
        assert w.camera.gain == pytest.approx(gain / 0.7, rel=0.02)
        assert np.abs(again[box].astype(float) - held[box]).mean() < 2.0
    finally:
        per_frame.close()
        w.close()
