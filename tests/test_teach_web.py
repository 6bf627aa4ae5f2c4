"""The web teaching UI in headless Chromium: a teaching session, the token gate, spoken commands
(keylfd.teach.web*)."""

from __future__ import annotations

import os
import shutil
import subprocess
import time
import urllib.error
import urllib.request
from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

pytest.importorskip("viser", reason="the web UI needs the 'web' extra (viser)")
pytest.importorskip("mujoco", reason="the web UI shows the MuJoCo simulation (the 'sim' extra)")

from _teach_web_helpers import WAIT, box, ee, lid, wait  # noqa: E402

from keylfd.execution import poses  # noqa: E402
from keylfd.errors import CommandError  # noqa: E402

CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--enable-unsafe-swiftshader",
                 "--disable-background-networking", "--disable-component-update", "--disable-sync",
                 "--no-first-run"]
GIZMO_SCALE = 0.15  # the hand gizmo's size in web_gui
#: Software WebGL renders every frame on the CPU: a small page at half resolution keeps the tests quick.
PAGE = {"viewport": {"width": 960, "height": 720}, "device_scale_factor": 0.5}
WAIT_MS = WAIT * 1000  # playwright's waits, in milliseconds


# -- the page in headless Chromium -----------------------------------------------------------------
@pytest.fixture(scope="module")
def browser():
    sync_api = pytest.importorskip("playwright.sync_api",
                                   reason="the browser tests need the playwright package")
    if not os.path.exists(CHROMIUM):
        pytest.skip(reason=f"the browser tests need Chromium at {CHROMIUM}")
    os.environ.setdefault("MUJOCO_GL", "egl")
    with sync_api.sync_playwright() as p:
        b = p.chromium.launch(executable_path=CHROMIUM, args=CHROMIUM_ARGS)
        yield b
        b.close()


def _page(browser):
    """A page whose every wait (playwright's default: 30 s) is :data:`WAIT`."""
    page = browser.new_page(**PAGE)
    page.set_default_timeout(WAIT_MS)
    page.set_default_navigation_timeout(WAIT_MS)
    return page


def _press(page, app, phrase: str, expect: str):
    """Click a command button in the page; wait until the session answers with ``expect`` in its message."""
    before = app.teaching.last_feedback
    page.get_by_role("button", name=phrase, exact=True).click(timeout=WAIT_MS)
    fb = wait(lambda: app.teaching.last_feedback if app.teaching.last_feedback is not before else None,
              f"feedback to {phrase!r}")
    assert fb.ok and expect in fb.message, fb
    return fb


def _inputs(page, label: str):
    """The input(s) of the viser GUI row labelled ``label`` (a vector row has three)."""
    row = page.locator("label").filter(has_text=label).first
    return row.locator("xpath=ancestor::div[contains(@class,'mantine-Flex-root')][1]").locator("input")


def _typed_box(page):
    """The typed-command box: a text area, so that Enter reaches the server (and sends)."""
    row = page.locator("label").filter(has_text="typed command").first
    return row.locator("xpath=ancestor::div[contains(@class,'mantine-Flex-root')][1]").locator("textarea")


def _set_vector(page, label: str, values) -> None:
    inputs = _inputs(page, label)
    for i, v in enumerate(values):
        inputs.nth(i).fill(f"{v:.4f}")
        inputs.nth(i).press("Enter")


def _drag_gizmo(page, app, gizmo, axis, distance: float) -> None:
    """Drag a transform gizmo's arrow along ``axis`` (robot frame) by ``distance`` metres with the mouse.

    The screen points come from the browser's own camera as viser reports it (OpenCV axes, vertical fov).
    """
    cam = next(iter(app.server.get_clients().values())).camera
    rot, height = Rotation.from_quat(cam.wxyz, scalar_first=True).as_matrix(), PAGE["viewport"]["height"]
    focal = (height / 2) / np.tan(cam.fov / 2)

    def screen(point):
        x, y, z = rot.T @ (np.asarray(point) - cam.position)
        return focal * x / z + PAGE["viewport"]["width"] / 2, focal * y / z + height / 2

    origin, axis = np.asarray(gizmo.position, dtype=float), np.asarray(axis, dtype=float)
    grab = origin + 0.75 * GIZMO_SCALE * axis  # on the arrow's shaft
    (x0, y0), (x1, y1) = screen(grab), screen(grab + distance * axis)
    page.mouse.move(x0, y0)
    page.mouse.down()
    for k in range(1, 11):
        page.mouse.move(x0 + (x1 - x0) * k / 10, y0 + (y1 - y0) * k / 10)
        time.sleep(0.03)
    page.mouse.up()


def _guide(page, app, target_xyz) -> np.ndarray:
    _set_vector(page, "hand target (m)", target_xyz)
    page.get_by_role("button", name="guide hand to target", exact=True).click()
    wait(lambda: np.linalg.norm(ee(app)[:3] - target_xyz) < 2e-3, "the arm to reach the target")
    return ee(app)


def test_teaching_in_the_browser(browser, tmp_path):
    from keylfd.teach.store import Store
    from keylfd.teach.web.app import WebTeacher

    db = tmp_path / "sessions.sqlite"
    def learner(demos):
        return SimpleNamespace(action_model=SimpleNamespace(means_=np.concatenate(demos.action_sequences())))

    def trier(skill, robot, camera, perceive, **kw):
        return f"success (test trier, {len(skill.action_model.means_)} states)"

    with WebTeacher(db, skills=["close_box"], port=0, seed=0,
                    session_options={"learner": learner, "trier": trier}) as app:
        assert app.url.startswith("http://127.0.0.1:")
        page = _page(browser)
        page.goto(app.url)
        _press(page, app, "let's begin the experiment", "begun")
        _press(page, app, "let's learn a new skill", "close_box")
        _press(page, app, "release your arm", "released")
        _press(page, app, "I will guide you", "kinesthetic")
        ee0 = ee(app)
        _press(page, app, "start here", "keyframe 1")
        # A real drag of the hand gizmo's x arrow in the canvas ...
        _drag_gizmo(page, app, app.panel.hand_gizmo, [1.0, 0.0, 0.0], 0.06)
        wait(lambda: not app.panel._dragging_hand and app.panel.hand_gizmo.position[0] - ee0[0] > 0.03,
              "the gizmo drag to end")
        dragged = np.array(app.panel.hand_gizmo.position, dtype=float) - ee0[:3]
        assert abs(dragged[0] - 0.06) < 0.01 and np.abs(dragged[1:]).max() < 2e-3, dragged
        targets = [np.array(app.panel.hand_gizmo.position, dtype=float), ee0[:3] + [0.10, -0.05, -0.15]]
        wait(lambda: np.linalg.norm(ee(app)[:3] - targets[0]) < 2e-3, "the arm to follow the gizmo")
        _press(page, app, "go here", "keyframe 2")
        # ... then the gizmo's numeric twin.
        _guide(page, app, targets[1])
        _press(page, app, "end here", "saved with 3 keyframes")
        page.get_by_text("3 end here", exact=False).wait_for(timeout=WAIT_MS)  # the keyframe list

        # Typed commands; learning and trying with stand-ins (real learning needs more demonstrations).
        _typed_box(page).fill("Learn")
        before = app.teaching.last_feedback
        page.get_by_role("button", name="send", exact=True).click()
        fb = wait(lambda: app.teaching.last_feedback if app.teaching.last_feedback is not before else None,
                  "feedback to 'learn'")
        assert fb.ok and "learned close_box from 1" in fb.message
        assert len(app.teaching.learned_frames) == 3
        _press(page, app, "try it", "success (test trier, 3 states)")
        page.get_by_text("Last try: tried close_box: success").wait_for(timeout=WAIT_MS)

        # Goal-only demonstration: the arm is held out of the way, the teacher moves the box and closes its
        # lid.
        _guide(page, app, ee0[:3])
        _press(page, app, "hold your arm", "held")
        held_at = ee(app)
        _press(page, app, "watch me do it", "goal-only")
        box0 = box(app)
        _press(page, app, "start here", "keyframe 1")
        _set_vector(page, "object position (m)", box0[:3] + [0.04, 0.03, 0.0])
        page.get_by_role("button", name="move object to target", exact=True).click()
        wait(lambda: np.linalg.norm(box(app)[:3] - box0[:3] - [0.04, 0.03, 0]) < 1e-3, "the box to move")
        _press(page, app, "go here", "keyframe 2")
        slider = page.get_by_role("slider")
        slider.focus()
        slider.press("Home")  # the hinge slider's minimum: closed
        wait(lambda: lid(app) < 1.0, "the lid to close")
        _press(page, app, "end here", "saved with 3 keyframes")
        lid_at_end = lid(app)
        arm_still = np.linalg.norm(ee(app)[:3] - held_at[:3])

        page.get_by_role("button", name="show point cloud", exact=True).click()
        page.get_by_text("point cloud of the overhead camera:").wait_for(timeout=WAIT_MS)
        assert len(app.mirror._overlays["cloud"]) == 1
        world_before = app.world
        page.get_by_role("button", name="reset scene", exact=True).click()
        page.get_by_text("scene reset: close_box, pose 1, seed 1").wait_for(timeout=WAIT_MS)
        assert app.world is not world_before and app.world.seed == 1 and "cloud" not in app.mirror._overlays
        assert lid(app) > 100  # a fresh, open box
        page.close()

    with Store(db, recover=False) as store:
        demos = store.list_demos()
        assert [(d["kind"], d["status"], d["n_keyframes"]) for d in demos] == [
            ("kinesthetic", "complete", 3), ("goal_only", "complete", 3)]
        kin = store.keyframe_data(demos[0]["id"])
        goal = store.keyframe_data(demos[1]["id"])
    # Kinesthetic: the end-effector poses are where the gizmo's numeric twin sent the hand ...
    assert [k["command"] for k in kin] == ["start here", "go here", "end here"]
    np.testing.assert_allclose(kin[0]["ee_pose"][:3], ee0[:3], atol=2e-3)
    for k, target in zip(kin[1:], targets):
        assert np.linalg.norm(k["ee_pose"][:3] - target) < 3e-3
        assert np.degrees(poses.pose_error(k["ee_pose"], ee0)[1]) < 2.0  # orientation kept
    # ... and the action keyframes are those poses in the frame of the first keyframe's perceived box.
    for k in kin:
        dpos, dang = poses.pose_error(k["action"], poses.robot_to_object(kin[0]["box_pose"], k["ee_pose"]))
        assert dpos < 1e-6 and dang < 1e-6
    # Goal-only: no action; the perceived box follows the object moved by hand, the arm did not move.
    assert all("action" not in k for k in goal)
    shift = goal[1]["box_pose"][:3] - goal[0]["box_pose"][:3]
    assert np.linalg.norm(shift[:2] - [0.04, 0.03]) < 0.01, shift
    assert lid_at_end < 1.0  # held shut by the teacher until "end here"
    assert arm_still < 2e-3


def test_remote_address_needs_the_flag_and_the_token(browser, tmp_path):
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    import viser
    from keylfd.teach.web.app import WebTeacher

    with pytest.raises(CommandError, match="--allow-remote"):
        WebTeacher(tmp_path / "a.sqlite", skills=["touch"], host="127.0.0.2", port=0)
    # 127.0.0.2 is loopback too, but for keylfd any address other than 127.0.0.1 counts as remote.
    with WebTeacher(tmp_path / "b.sqlite", skills=["touch"], host="127.0.0.2", port=0, allow_remote=True,
                    token="let-me-in") as app:
        base = f"http://127.0.0.2:{app.port}/"
        assert app.url == base + "?token=let-me-in"
        for url in (base, base + "?token=wrong", base + "index.html"):
            with pytest.raises(urllib.error.HTTPError) as err:
                urllib.request.urlopen(url, timeout=WAIT)
            assert err.value.code == 403
        protocol = [f"viser-v{viser.__version__}"]
        with pytest.raises(InvalidStatus) as err:
            connect(f"ws://127.0.0.2:{app.port}/", subprotocols=protocol, open_timeout=WAIT)
        assert err.value.response.status_code == 403
        with connect(f"ws://127.0.0.2:{app.port}/?token=let-me-in", subprotocols=protocol, max_size=None,
                     open_timeout=WAIT) as ws:
            assert len(ws.recv(timeout=WAIT)) > 0  # viser's scene and GUI, relayed by the gate

        page = _page(browser)
        assert page.goto(base).status == 403
        assert page.goto(app.url).status == 200
        # The page's own websocket carries the cookie the gate set with the page: the session answers.
        _press(page, app, "let's begin the experiment", "begun")
        page.close()
        assert app.gate.refused_ >= 5


@pytest.mark.skipif(shutil.which("espeak-ng") is None,
                    reason="espeak-ng is needed to synthesise the spoken command")
def test_spoken_command_from_an_uploaded_wav(browser, tmp_path):
    pytest.importorskip("pocketsphinx", reason="speech recognition needs the 'speech' extra")
    from keylfd.teach.web.app import WebTeacher

    wavs = {}
    for key, text in (("release", "release your arm"), ("other", "the weather is nice today")):
        wavs[key] = tmp_path / f"{key}.wav"
        subprocess.run(["espeak-ng", "-v", "en-us", "-s", "150", "-w", str(wavs[key]), text], check=True)
    with WebTeacher(tmp_path / "s.sqlite", skills=["touch"], port=0) as app:
        page = _page(browser)
        page.goto(app.url)
        upload = page.locator("input[type=file]")
        upload.set_input_files(str(wavs["other"]))
        page.get_by_text("other.wav: no command recognised").wait_for(timeout=WAIT_MS)
        assert app.session.state.value == "not started"
        upload.set_input_files(str(wavs["release"]))
        fb = wait(lambda: app.teaching.last_feedback, "the spoken command's feedback")
        # Heard and handed to the session, which refuses it before the experiment has begun.
        assert fb.command == "release your arm" and not fb.ok and "not begun" in fb.message
        page.get_by_text("cannot 'release your arm' now").wait_for(timeout=WAIT_MS)
        page.close()


def test_buttons_follow_the_state_and_enter_sends_the_typed_command(browser, tmp_path):
    from keylfd.teach.web.app import WebTeacher

    with WebTeacher(tmp_path / "e.sqlite", skills=["touch"], port=0) as app:
        page = _page(browser)
        page.goto(app.url)

        def button(phrase):
            return page.get_by_role("button", name=phrase, exact=True)

        wait(lambda: button("start here").is_disabled(), "'start here' to be disabled before the experiment")
        assert button("let's begin the experiment").is_enabled() and button("try it").is_disabled()
        box = _typed_box(page)
        box.click()
        box.press_sequentially("let's begin the experiment", delay=10)
        box.press("Enter")
        fb = wait(lambda: app.teaching.last_feedback, "the typed command to be carried out")
        assert fb.ok and fb.command == "let's begin the experiment"
        wait(lambda: box.input_value() == "", "the box to be emptied")
        wait(lambda: button("let's begin the experiment").is_disabled(),
             "'let's begin' to be disabled once done")
        assert button("let's learn a new skill").is_enabled() and button("start here").is_disabled()
        page.close()
