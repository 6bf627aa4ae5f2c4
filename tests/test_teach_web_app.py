"""The web teaching app without a browser: geometry, hosts, the scene mirror, controls, the command line."""

from __future__ import annotations

import os
import time
import urllib.error
import urllib.request
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

pytest.importorskip("viser", reason="the web UI needs the 'web' extra (viser)")
pytest.importorskip("mujoco", reason="the web UI shows the MuJoCo simulation (the 'sim' extra)")

import mujoco  # noqa: E402
from _teach_web_helpers import WAIT, box, ee, lid, wait  # noqa: E402

from keylfd.execution import poses  # noqa: E402
from keylfd.errors import CommandError, InvalidChoiceError  # noqa: E402
from keylfd.teach.web.gate import check_host  # noqa: E402
from keylfd.teach.web.mirror import SceneMirror, geom_mesh, learned_state_frames  # noqa: E402

G = mujoco.mjtGeom


@pytest.mark.parametrize("kind, size, half_extent", [
    ("box", [0.1, 0.2, 0.3], [0.1, 0.2, 0.3]),
    ("sphere", [0.05, 0, 0], [0.05, 0.05, 0.05]),
    ("ellipsoid", [0.05, 0.1, 0.2], [0.05, 0.1, 0.2]),
    # MuJoCo: capsule size = (radius, half length of the cylinder part); cylinder = (radius, half height).
    ("capsule", [0.05, 0.1, 0], [0.05, 0.05, 0.15]),
    ("cylinder", [0.05, 0.1, 0], [0.05, 0.05, 0.1]),
])
def test_geom_meshes_have_mujoco_extents(kind, size, half_extent):
    mesh = geom_mesh(kind, np.array(size, dtype=float))
    lo, hi = mesh.bounds
    np.testing.assert_allclose(hi, half_extent, atol=2e-3)
    np.testing.assert_allclose(lo, -np.array(half_extent), atol=2e-3)
    assert geom_mesh("plane", np.ones(3)) is None


def test_hosts_other_than_localhost_need_the_flag_and_get_a_token():
    assert check_host("127.0.0.1", False, None) is None
    with pytest.raises(CommandError, match="--allow-remote"):
        check_host("0.0.0.0", False, None)
    with pytest.raises(CommandError, match="IP address"):
        check_host("example.org", True, None)
    assert check_host("127.0.0.2", True, "abc-DEF_123") == "abc-DEF_123"
    with pytest.raises(CommandError, match="token"):
        check_host("127.0.0.2", True, "a&b=c")
    t1, t2 = check_host("127.0.0.2", True, None), check_host("127.0.0.2", True, None)
    assert len(t1) >= 20 and t1 != t2


def test_learned_states_are_shown_in_the_robot_frame():
    rng = np.random.default_rng(3)
    means = np.concatenate([rng.normal(size=(4, 3)) * 0.1,
                            Rotation.random(4, random_state=1).as_quat(scalar_first=True)],
                           axis=1)
    raw = means.copy()
    raw[:, 3:] *= np.array([[1.7], [-0.6], [1.0], [2.5]])  # HMM means: unnormalised, either sign
    obj = np.concatenate([[0.5, -0.1, 0.05],
                          Rotation.from_euler("z", 40, degrees=True).as_quat(scalar_first=True)])
    frames = learned_state_frames(SimpleNamespace(action_model=SimpleNamespace(means_=raw)), obj)
    for (_label, pose), mean in zip(frames, means):
        np.testing.assert_allclose(poses.matrix_from_pose(pose),
                                   poses.matrix_from_pose(obj) @ poses.matrix_from_pose(mean), atol=1e-9)
    assert [f[0] for f in frames] == ["s0", "s1", "s2", "s3"]


class _RecordingScene:
    """Stands in for viser's scene API: records nodes and the pose updates sent to them."""

    def __init__(self):
        self.nodes: dict[str, SimpleNamespace] = {}
        self.sent: list[str] = []

    def _add(self, name, **kw):
        scene = self

        class Node(SimpleNamespace):
            def __setattr__(self, key, value):
                if key == "position":
                    scene.sent.append(name)
                super().__setattr__(key, value)

            def remove(self):
                scene.nodes.pop(name, None)

        node = Node(**{k: v for k, v in kw.items() if k in ("position", "wxyz")})
        self.nodes[name] = node
        return node

    def add_frame(self, name, *_args, **kw):
        return self._add(name, **kw)

    add_mesh_simple = add_grid = add_point_cloud = add_label = add_frame


def test_mirror_sends_only_moved_bodies_at_their_physics_pose():
    from keylfd.sim.scenes import make_scene
    from keylfd.sim.world import World

    from keylfd.teach.frontends.simulation import body_poses, scene_geometry, scene_key

    world = World(make_scene("close_box", 1, seed=0), seed=0, camera=False)
    scene = _RecordingScene()
    mirror = SceneMirror(scene)
    mirror.build(scene_geometry(world), *body_poses(world))
    m = world.model
    assert mirror.n_geoms_ == int(np.sum(m.geom_type != G.mjGEOM_PLANE))  # every solid geom is drawn

    def update():
        return mirror.update(scene_key(world), *body_poses(world), lambda: scene_geometry(world))

    world.advance(1.0)
    update()  # the lid and box settle a little
    scene.sent.clear()
    assert update() == 0
    world.set_compliant(True)
    world.guide(world.ee_pose() + np.array([0.05, 0.0, -0.05, 0, 0, 0, 0]))
    n = update()
    hand = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "hand")
    assert n >= 1 and f"/sim/b{hand}" in scene.sent
    assert "/sim/b0" not in scene.sent and f"/sim/b{m.body('table').id}" not in scene.sent
    np.testing.assert_allclose(scene.nodes[f"/sim/b{hand}"].position, world.data.xpos[hand])


def test_hand_gizmo_guides_the_arm_only_when_released(tmp_path):
    from keylfd.teach.web.app import WebTeacher

    with WebTeacher(tmp_path / "g.sqlite", skills=["close_box"], port=0) as app:
        home = ee(app)
        tilt = Rotation.from_euler("x", 20, degrees=True).as_quat(scalar_first=True)
        target = poses.compose(home, np.concatenate([[0.04, -0.03, 0.08], tilt]))  # in the hand's frame

        def drag_to(pose):  # what viser hands the gizmo's callback when a drag ends
            app.panel._on_hand_gizmo(SimpleNamespace(phase="end", target=SimpleNamespace(position=pose[:3],
                                                                                          wxyz=pose[3:])))

        app.command("let's begin the experiment")
        drag_to(target)
        assert "release your arm" in app.notice
        # The held arm stays; the refresh thread puts the gizmo back on the hand.
        wait(lambda: np.allclose(app.panel.hand_gizmo.position, home[:3], atol=1e-3),
             "the gizmo to snap back")
        assert np.linalg.norm(ee(app)[:3] - home[:3]) < 2e-3
        assert app.command("release your arm").ok
        drag_to(target)
        wait(lambda: poses.pose_error(ee(app), target)[0] < 2e-3, "the released arm to follow")
        dpos, dang = poses.pose_error(ee(app), target)
        assert np.degrees(dang) < 2.0
        np.testing.assert_allclose(app.panel.hand_xyz.value, target[:3], atol=1e-4)  # the numeric twin


def test_command_line_serves_until_interrupted(tmp_path):
    import signal
    import subprocess
    import sys

    cmd = [sys.executable, "-m", "keylfd.teach.web", str(tmp_path / "c.sqlite"), "--skills", "touch"]
    env = {**os.environ, "MUJOCO_GL": "egl"}
    refused = subprocess.run(cmd + ["--host", "127.0.0.2"], capture_output=True, text=True, timeout=WAIT,
                             env=env)
    assert refused.returncode == 2 and "--allow-remote" in refused.stderr
    proc = subprocess.Popen(cmd + ["--port", "0"], stdout=subprocess.PIPE, text=True, env=env)
    try:
        url = None
        for line in proc.stdout:
            if line.startswith("keylfd teaching UI: "):
                url = line.split(": ", 1)[1].strip()
                break
        assert url is not None and url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(url, timeout=WAIT) as page:
            assert page.status == 200 and b"<html" in page.read(2000).lower()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=WAIT) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_object_controls_follow_the_physics(tmp_path):
    from keylfd.teach.web.app import WebTeacher

    with WebTeacher(tmp_path / "o.sqlite", skills=["close_box"], port=0) as app:
        (hinge, slider, _scale), = app.panel._sliders
        assert hinge.name == "box_hinge" and slider.value == pytest.approx(110, abs=1)
        # Let go of the lid just past vertical, towards the box: it falls shut, and the slider shows it.
        app.set_joint("box_hinge", np.radians(80), hold=False)
        wait(lambda: lid(app) < 3.0, "the lid to fall shut")
        wait(lambda: slider.value < 3.0, "the slider to follow the lid")
        # Held, an object stays where the teacher put it, even in mid-air; released, it falls.
        start = box(app)
        lifted = start + np.array([0, 0, 0.10, 0, 0, 0, 0])
        app.move_object("box", lifted, hold=True)
        time.sleep(3 * 1.0 / app.rate_hz + 0.5)
        # (box() reads between refresh ticks: inside one, the box falls for a control tick before it is put
        # back)
        np.testing.assert_allclose(box(app)[:3], lifted[:3], atol=1e-6)
        app.release_objects()
        wait(lambda: box(app)[2] < start[2] + 0.01, "the released box to fall")
        # The inputs follow it.
        np.testing.assert_allclose(app.panel.object_xyz.value[:2], start[:2], atol=0.02)
        with pytest.raises(InvalidChoiceError, match="object"):
            app.move_object("no such object", start)


def test_a_new_skill_brings_its_scene(tmp_path):
    from keylfd.teach.web.app import WebTeacher

    with WebTeacher(tmp_path / "n.sqlite", skills=["touch", "close_box"], port=0) as app:
        first = app.world
        assert first.scene.name == "touch" and app.panel._sliders == []
        assert app.command("let's begin the experiment").ok and app.command("release your arm").ok
        assert app.command("let's learn a new skill").ok and app.world is first  # already the touch scene
        assert app.command("let's learn a new skill").ok
        assert app.world.scene.name == "close_box" and app.world is not first
        assert app.world.controller.compliant  # the arm stays released, as the teacher said
        assert [h.name for h, _s, _k in app.panel._sliders] == ["box_hinge"]
        assert app.mirror.n_geoms_ == int(np.sum(app.world.model.geom_type != G.mjGEOM_PLANE))
        assert app.panel.object_choice.options == ("box",)


def test_try_it_options_and_the_reset_between_tries(tmp_path):
    from keylfd.teach.web.app import WebTeacher

    with WebTeacher(tmp_path / "t.sqlite", skills=["close_box"], port=0) as app:
        assert app.session.tries == 3 and app.session.early_stop
        app.panel.tries.value = 2  # the page's controls set how "try it" runs
        app.panel.early.value = False
        wait(lambda: app.session.tries == 2 and not app.session.early_stop, "the try-it options")
        with pytest.raises(InvalidChoiceError, match="tries"):
            app.panel.tries.value = 0
            app.panel._try_options()
        assert app.session.tries == 2
        start_lid, start_ee = lid(app), ee(app)
        assert app.command("let's begin the experiment").ok and app.command("close your hand").ok
        app.set_joint("box_hinge", np.radians(40), hold=True)
        # Between tries the scene goes back to its start (lid, arm) and the hand stays as the teacher left it.
        assert app._in_session_thread(app._retry_reset) == "scene reset"
        assert lid(app) == pytest.approx(start_lid, abs=1.0) and "box_hinge" not in app.scene.held
        np.testing.assert_allclose(ee(app)[:3], start_ee[:3], atol=2e-3)
        assert app.world.hand_opening() < app.world.arm.hand_open


def test_labels_at_one_spot_are_merged_not_drawn_over_each_other():
    from keylfd.teach.web.mirror import merged_labels

    spots = merged_labels([("1 start here", [0.5, 0.0, 0.2]), ("2 go here", [0.6, 0.0, 0.2]),
                           ("3 close your hand", [0.6, 0.004, 0.2]), ("4 end here", [0.5, 0.0, 0.2])])
    assert [t for t, _ in spots] == ["1 start here · 4 end here", "2 go here · 3 close your hand"]
    np.testing.assert_allclose(spots[1][1], [0.6, 0.0, 0.2])
    assert len(merged_labels([("a", [0, 0, 0]), ("b", [0.02, 0, 0])])) == 2


@pytest.mark.parametrize("wildcard", ["0.0.0.0", "::"])
def test_a_wildcard_address_prints_addresses_one_can_open(wildcard):
    import socket

    from keylfd.teach.web.serve import page_urls

    urls = page_urls(wildcard, 8123, "tok-12345678")
    assert urls[0] == f"http://{socket.gethostname()}:8123/?token=tok-12345678"
    assert all("0.0.0.0" not in u and "[::]" not in u and "127." not in u for u in urls)
    assert all(u.endswith(":8123/?token=tok-12345678") for u in urls)
    assert page_urls("10.1.2.3", 80, None) == ["http://10.1.2.3:80/"]


def test_viser_loopback_port_is_closed_without_the_gate_and_not_printed(tmp_path, capfd):
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    import viser
    from keylfd.teach.web.app import WebTeacher

    with WebTeacher(tmp_path / "r.sqlite", skills=["touch"], host="127.0.0.2", port=0, allow_remote=True,
                    token="let-me-in") as app:
        inner = app.server.get_port()
        # Another account on this machine, straight to viser's loopback port: refused, page and websocket.
        with pytest.raises(urllib.error.HTTPError) as err:
            urllib.request.urlopen(f"http://127.0.0.1:{inner}/", timeout=WAIT)
        assert err.value.code == 403
        with pytest.raises(InvalidStatus) as err:
            connect(f"ws://127.0.0.1:{inner}/", subprotocols=[f"viser-v{viser.__version__}"],
                    open_timeout=WAIT)
        assert err.value.response.status_code == 403
        # Through the gate with the token: the page.
        with urllib.request.urlopen(app.url, timeout=WAIT) as page:
            assert page.status == 200 and b"<html" in page.read(2000).lower()
        out = capfd.readouterr().out
    assert f":{inner}" not in out and "viser" not in out.lower()  # no banner naming the loopback port


def test_command_buttons_are_enabled_only_when_valid(tmp_path):
    from keylfd.teach.web.app import WebTeacher

    def enabled(app):
        with app.lock:
            return {p for p, b in app.panel.buttons.items() if not b.disabled}

    with WebTeacher(tmp_path / "b.sqlite", skills=["touch"], port=0) as app:
        assert len(app.panel.buttons) == 13
        # Written out from Table 1's order of things, independently of the session's transition table.
        assert enabled(app) == {"let's begin the experiment"}
        app.command("let's begin the experiment")
        assert enabled(app) == {"release your arm", "hold your arm", "close your hand", "open your hand",
                                "let's learn a new skill"}
        app.command("let's learn a new skill")
        assert {"start here", "learn", "try it", "watch me do it"} <= enabled(app)
        assert not {"go here", "end here", "let's begin the experiment"} & enabled(app)
        app.command("start here")
        assert enabled(app) == {"release your arm", "hold your arm", "close your hand", "open your hand",
                                "go here", "end here"}
