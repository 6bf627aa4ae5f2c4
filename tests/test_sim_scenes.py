"""Scenes of the simulation: registry, poses, physics of the lid and the beans, object frames, perception."""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from keylfd.execution import poses as P
from keylfd.errors import InvalidChoiceError
from keylfd.sim.scene import CONTACT_LOOSE, EmptyScene, Outcome, Scene, tilt_deg
from keylfd.sim.scenes import SCENES, close_box, make_scene, pour
from keylfd.sim.scenes.placements import JITTER_XY, JITTER_YAW_DEG, POSES
from keylfd.sim.world import World


def _world(name: str, pose: int = 1, seed: int = 0, **options) -> World:
    return World(make_scene(name, pose, **options), seed=seed, camera=False)


def _hold(world: World, seconds: float) -> None:
    world.step(int(round(seconds / world.timestep)))


# -- registry ---------------------------------------------------------------------------


def test_registry_names_and_protocol():
    assert set(SCENES) == {"touch", "close_box", "pour"}
    for name in SCENES:
        scene = make_scene(name, 1)
        assert scene.name == name
        assert isinstance(scene, Scene)
    assert isinstance(make_scene("empty"), EmptyScene)


def test_make_scene_rejects_unknown_names_and_poses_listing_the_valid_ones():
    with pytest.raises(InvalidChoiceError) as err:
        make_scene("juggle", 1)
    assert "close_box" in str(err.value) and "pour" in str(err.value) and "touch" in str(err.value)
    for bad in (0, 4, "2", 1.0, True):
        with pytest.raises(InvalidChoiceError) as err:
            make_scene("pour", bad)
        assert "1, 2, 3" in str(err.value)


def test_pose_jitter_is_bounded_seeded_and_changes_the_scene():
    for skill, placements in POSES.items():
        assert len(placements) == 3
        for pose in (1, 2, 3):
            nominal = placements[pose - 1]
            a = make_scene(skill, pose, seed=5)
            b = make_scene(skill, pose, seed=5)
            c = make_scene(skill, pose, seed=6)
            wa, wb, wc = (World(s, camera=False) for s in (a, b, c))
            pa, pb, pc = (s.placement_ for s in (a, b, c))
            assert pa == pb and pa != pc
            assert np.all(np.abs(np.subtract(pa.xy, nominal.xy)) <= JITTER_XY + 1e-12)
            assert abs(np.degrees(pa.yaw - nominal.yaw)) <= JITTER_YAW_DEG + 1e-9
            np.testing.assert_array_equal(wa.object_pose(), wb.object_pose())
            assert not np.allclose(wa.object_pose(), wc.object_pose())


def test_outcome_to_dict_is_json_ready():
    out = Outcome(True, {"a": np.float64(1.5)}, "fine").to_dict()
    assert out == {"success": True, "reason": "fine", "a": 1.5}
    assert type(out["a"]) is float


# -- close_box physics ----------------------------------------------------------------------


def _set_lid(world: World, deg: float) -> None:
    world.scene.set_lid_angle_deg(world, deg)


def test_set_lid_angle_turns_the_lid_stops_it_and_forwards_on_request():
    w = _world("close_box", 2)
    lid = w.model.body("box_lid").id
    _set_lid(w, 80.0)
    w.advance(0.1)  # falling shut: the hinge turns
    hinge_dof = w.model.jnt_dofadr[w.model.joint("box_hinge").id]
    assert abs(w.data.qvel[hinge_dof]) > 0.1
    w.scene.set_lid_angle_deg(w, 30.0, forward=False)
    assert w.scene.lid_angle_deg(w) == pytest.approx(30.0, abs=1e-9) and w.data.qvel[hinge_dof] == 0.0
    before = w.data.xquat[lid].copy()
    mujoco.mj_forward(w.model, w.data)  # forward=False left the derived poses to the caller
    assert not np.allclose(w.data.xquat[lid], before)
    w.scene.set_lid_angle_deg(w, 0.0)
    assert w.outcome().success and w.scene.lid_angle_deg(w) == pytest.approx(0.0, abs=1e-9)


def test_box_mass_size_and_colours():
    w = _world("close_box", 1, jitter=False)
    m = w.model
    body = m.body_mass[m.body("box").id]
    lid = m.body_mass[m.body("box_lid").id]
    assert 0.3 <= body + lid <= 0.6
    size = w.scene.object_size(w)  # lid open behind the box: the box body alone
    np.testing.assert_allclose(size, close_box.SIZE, atol=1e-6)
    parts = ("box_back", "box_lid_inside", "box_lid_outside")
    colours = {tuple(m.mat_rgba[m.geom_matid[m.geom(g).id]]) for g in parts}
    assert len(colours) == 3


def test_lid_rests_open_against_its_stop_and_the_initial_state_fails():
    w = _world("close_box", 2)
    _hold(w, 2.0)
    sc = w.scene
    assert sc.lid_angle_deg(w) == pytest.approx(close_box.REST_ANGLE_DEG, abs=1.0)
    out = w.outcome()
    assert not out.success and "lid open" in out.reason
    assert out.quantities["box_tilt_deg"] < 0.5 and out.quantities["box_shift_m"] < 1e-3


def test_lid_falls_shut_past_vertical_and_back_open_before_it():
    w = _world("close_box", 1)
    _set_lid(w, 80.0)  # pushed past vertical: gravity closes it
    _hold(w, 2.0)
    assert w.scene.lid_angle_deg(w) < 2.0
    assert w.outcome().success
    w.reset()
    _set_lid(w, 97.0)  # pushed, but not past vertical: it falls back onto the stop
    _hold(w, 2.0)
    assert w.scene.lid_angle_deg(w) > 105.0
    assert not w.outcome().success


def test_close_box_outcome_detects_tilt_and_displacement():
    w = _world("close_box", 3)
    _set_lid(w, 0.0)
    assert w.outcome().success
    m, d = w.model, w.data
    adr = m.jnt_qposadr[m.joint("box_free").id]
    start = d.qpos[adr : adr + 7].copy()
    d.qpos[adr : adr + 2] += [0.04, 0.0]
    mujoco.mj_forward(m, d)
    out = w.outcome()
    assert not out.success and out.quantities["box_shift_m"] == pytest.approx(0.04, abs=1e-9)
    d.qpos[adr : adr + 7] = start
    tilt = Rotation.from_quat(start[3:], scalar_first=True) * Rotation.from_euler("x", 8, degrees=True)
    d.qpos[adr + 3 : adr + 7] = tilt.as_quat(scalar_first=True)
    mujoco.mj_forward(m, d)
    out = w.outcome()
    assert not out.success and out.quantities["box_tilt_deg"] == pytest.approx(8.0, abs=1e-6)


def test_box_object_frame_matches_the_analytic_offset():
    for pose in (1, 2, 3):
        w = _world("close_box", pose, seed=pose)
        sc = w.scene
        box = sc.box_pose(w)
        for deg in (close_box.REST_ANGLE_DEG, 60.0, 0.0):
            _set_lid(w, deg)
            expected = P.compose(box, np.concatenate([close_box.object_offset(deg), [1, 0, 0, 0]]))
            dp, da = P.pose_error(w.object_pose(), expected)
            assert dp < 1e-9 and da < 1e-9
    assert tilt_deg(np.array([1.0, 0, 0, 0])) == 0.0


# -- pour --------------------------------------------------------------------------------


def test_beans_start_in_the_cup_stay_there_and_never_touch_the_arm():
    w = _world("pour", 1)
    sc = w.scene
    assert sc.n_beans >= 40
    assert sc.beans_in_cup(w).all()
    _hold(w, 1.0)
    assert sc.beans_in_cup(w).all()
    out = w.outcome()
    assert not out.success and out.quantities["beans_in_cup"] == sc.n_beans
    m = w.model
    beans = [m.geom(f"bean{i}").id for i in range(sc.n_beans)]
    robot = ("link", "hand", "left_", "right_")
    arm = [g for g in range(m.ngeom)
           if m.body(m.geom_bodyid[g]).name.startswith(robot) and not m.geom(g).name.startswith("cup")]
    assert arm
    for b in beans:
        for g in arm:  # MuJoCo's contact filter: (contype_a & conaffinity_b) | (contype_b & conaffinity_a)
            assert not (m.geom_contype[b] & m.geom_conaffinity[g])
            assert not (m.geom_contype[g] & m.geom_conaffinity[b])
        assert m.geom_contype[b] == CONTACT_LOOSE
    r = m.geom_size[beans[0], 0]
    assert 0.006 <= r <= 0.008


def _drop_beans(world: World, centre_xy: np.ndarray, spacing: float = 0.02) -> None:
    """Put the beans on a grid 5 cm above the table around ``centre_xy`` and let them fall."""
    m, d = world.model, world.data
    n = world.scene.n_beans
    side = int(np.ceil(np.sqrt(n)))
    for i in range(n):
        a = m.jnt_qposadr[m.joint(f"bean{i}_free").id]
        off = (np.array([i % side, i // side]) - (side - 1) / 2) * spacing
        d.qpos[a : a + 3] = [centre_xy[0] + off[0], centre_xy[1] + off[1], 0.05]
        d.qvel[m.jnt_dofadr[m.joint(f"bean{i}_free").id] : m.jnt_dofadr[m.joint(f"bean{i}_free").id] + 6] = 0
    mujoco.mj_forward(m, d)


def test_bean_count_by_position_in_the_bowl():
    w = _world("pour", 2, n_beans=16)
    bowl = w.object_pose()
    _drop_beans(w, bowl[:2], spacing=0.03)
    _hold(w, 1.0)
    out = w.outcome()
    assert out.success and out.quantities["beans_in_bowl"] == 16
    w.reset()
    _drop_beans(w, bowl[:2] + [0.0, 0.25], spacing=0.03)  # beside the bowl, on the table
    _hold(w, 1.0)
    out = w.outcome()
    assert not out.success and out.quantities["beans_spilled"] == 16
    assert np.all(w.scene.bean_positions(w)[:, 2] > 0.0)  # resting on the table, not through it


def test_pour_object_frame_is_the_bowl_box():
    w = _world("pour", 2, jitter=False)
    pose = w.object_pose()
    np.testing.assert_allclose(pose[:3], [*POSES["pour"][1].xy, pour.BOWL_SIZE[2] / 2], atol=1e-9)
    assert np.degrees(P.rotation(pose).magnitude()) == pytest.approx(30.0)


# -- determinism and perception -------------------------------------------------------------


def test_same_seed_same_physics():
    states = []
    for _ in range(2):
        w = _world("pour", 3, seed=4, n_beans=12)
        _hold(w, 0.5)
        states.append(w.data.qpos.copy())
    np.testing.assert_array_equal(states[0], states[1])


def test_perceived_box_dimensions_match_the_truth_open_and_closed():
    from keylfd.perception import perceive

    for pose in (1, 3):
        world = World(make_scene("close_box", pose), seed=pose, camera=True)
        try:
            for deg in (close_box.REST_ANGLE_DEG, 0.0):
                _set_lid(world, deg)
                percept = perceive(world.capture().cloud, near=world.object_pose()[:3])
                truth = world.scene.object_size(world)
                np.testing.assert_allclose(percept.box_size, truth, atol=0.01)
                np.testing.assert_allclose(percept.box_pose[:3], world.object_pose()[:3], atol=0.01)
        finally:
            world.close()
