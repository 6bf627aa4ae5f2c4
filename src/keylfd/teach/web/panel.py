"""The teaching page's controls (viser GUI) and gizmos, for :class:`keylfd.teach.web.app.WebTeacher`.

The panel reads the session through ``app.teaching`` (:class:`~keylfd.teach.web.teaching.Teaching`)
and the simulation only through ``app.scene`` (:class:`~keylfd.teach.web.scene.LiveScene`); every
action goes through the app's methods (and its lock).

Panel, top to bottom: the state, the skill, the next demonstration's mode, the
arm (released / held) and the valid commands; the last feedback; a button per
command of Table 1 plus ``learn`` and ``try it`` (enabled only while the
session accepts that command; with how many tries and whether to stop early),
and a text box for typed commands (Enter sends); the hand target (numeric twin of the hand gizmo); the object
controls for goal-only demonstrations; the scene (object pose, reset, point
cloud); the keyframes so far; the learned action states and the last verdict.
Spoken commands come as uploaded WAV files (:mod:`keylfd.teach.web.speech`).

Gizmo orientation inputs are Euler angles in degrees, extrinsic x-y-z
(``Rotation.from_euler("xyz", ..., degrees=True)``), of the end-effector or
object frame in the robot frame.  Push-to-talk records from the microphone of
the machine running keylfd, where it has one (see :mod:`keylfd.teach.web.speech`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np
from scipy.spatial.transform import Rotation

from keylfd.execution import poses
from keylfd.errors import InvalidChoiceError, KeylfdError
from keylfd.teach.phrases import Command
from keylfd.teach.session import Mode
from keylfd.teach.web.speech import TALK_SECONDS, microphone_available

if TYPE_CHECKING:
    from keylfd.teach.frontends.simulation import FreeBody

KEYFRAME_COLOUR = (230, 120, 20)
STATE_COLOUR = (40, 170, 90)


def _pose(position: Any, euler_deg: Any) -> np.ndarray:
    rot = Rotation.from_euler("xyz", np.asarray(euler_deg, dtype=float), degrees=True)
    return poses.pose_from_parts(np.asarray(position, dtype=float), rot)


def _euler(quat: np.ndarray) -> tuple[float, float, float]:
    e = Rotation.from_quat(np.asarray(quat, dtype=float), scalar_first=True).as_euler("xyz", degrees=True)
    return tuple(round(float(v), 2) for v in e)


def _moved(a: np.ndarray, b: np.ndarray | None, eps: float = 1e-4) -> bool:
    return b is None or float(np.max(np.abs(np.asarray(a) - np.asarray(b)))) > eps


class TeachingPanel:
    """Builds and refreshes the page's controls; every callback goes through the app (and its lock).

    ``app`` is the :class:`~keylfd.teach.web.app.WebTeacher` (not imported here: the app imports this module).
    """

    def __init__(self, app: Any):
        self.app = app
        gui, scene = app.server.gui, app.server.scene
        self.status = gui.add_markdown("")
        self.feedback = gui.add_markdown("")
        with gui.add_folder("Commands"):
            # Enabled only while the session's state machine accepts the command (see refresh).
            self.buttons = {cmd.phrase: gui.add_button(cmd.phrase) for cmd in Command}
            for phrase, button in self.buttons.items():
                button.on_click(lambda _e, c=phrase: self._safe(self.app.command, c))
            self.tries = gui.add_number("tries of try it", app.session.tries, min=1, max=10, step=1,
                                        hint="after a failure the scene is reset and another plan tried")
            self.early = gui.add_checkbox("early stop", app.session.early_stop,
                                          hint="stop the arm as soon as the goal model's score is too low")
            for w in (self.tries, self.early):
                w.on_update(lambda _e: self._safe(self._try_options))
            # Multi-line so that Enter reaches the server: as a newline in the value, which sends the line.
            self.typed = gui.add_text("typed command", "", multiline=True, hint="Enter sends it")
            self.typed.on_update(lambda e: self._send() if e.client is not None and "\n" in self.typed.value
                                 else None)
            gui.add_button("send").on_click(lambda _e: self._send())
            upload = gui.add_upload_button("spoken command (WAV file)", mime_type="audio/*",
                                           hint="a recorded utterance of one of the 11 commands")
            upload.on_upload(lambda e: self._safe(self.app.spoken, e.target.value.content,
                                                  e.target.value.name))
            if microphone_available():
                gui.add_button(f"push to talk ({TALK_SECONDS:g} s, robot's microphone)").on_click(
                    lambda _e: self._safe(self.app.talk))
        ee = app.scene.ee_pose()
        with gui.add_folder("Hand (guide the released arm)"):
            self.hand_xyz = gui.add_vector3("hand target (m)", tuple(round(float(v), 4) for v in ee[:3]),
                                            step=0.001)
            self.hand_rot = gui.add_vector3("hand rotation (deg)", _euler(ee[3:]), step=0.1)
            gui.add_button("guide hand to target").on_click(lambda _e: self._safe(self._guide_from_inputs))
        self.hand_gizmo = scene.add_transform_controls("/gizmo/hand", scale=0.15, position=ee[:3],
                                                       wxyz=ee[3:])
        self.hand_gizmo.on_update(self._on_hand_gizmo)
        self._dragging_hand = False
        self._hand_sent: np.ndarray | None = ee
        self.objects_folder = gui.add_folder("Object (goal-only demonstrations)")
        self.object_gizmo = scene.add_transform_controls("/gizmo/object", scale=0.2, visible=False)
        self.object_gizmo.on_update(self._on_object_gizmo)
        self._dragging_object = False
        self._object_sent: np.ndarray | None = None
        self._object_widgets: list[Any] = []
        with gui.add_folder("Scene"):
            self.pose_choice = gui.add_dropdown("object pose", ("1", "2", "3"),
                                                initial_value=str(app.scene.pose))
            gui.add_button("reset scene").on_click(lambda _e: self._safe(self._reset))
            gui.add_button("show point cloud").on_click(lambda _e: self._safe(self._cloud))
            gui.add_button("hide point cloud").on_click(lambda _e: self.app.mirror.clear("cloud"))
        self.keyframes = gui.add_markdown("")
        self.learned = gui.add_markdown("")
        self._shown_keyframes: list[str] | None = None
        self._shown_learned: int | None = None
        self.rebuild_objects()
        self.refresh()

    # -- callbacks ---------------------------------------------------------------------------
    def _safe(self, fn: Any, *args: Any) -> None:
        """Run a GUI action; a user mistake becomes the page's notice instead of a traceback."""
        try:
            fn(*args)
        except KeylfdError as err:
            self.app.notice = str(err)
            self.app.refresh_panel()

    def _send(self) -> None:
        # The first line typed (Enter ends it; pasted lines after it are dropped with it).
        text = next((line.strip() for line in self.typed.value.splitlines() if line.strip()), "")
        self.typed.value = ""
        if text:
            self._safe(self.app.command, text)

    def _guide_from_inputs(self) -> None:
        target = _pose(self.hand_xyz.value, self.hand_rot.value)
        self.hand_gizmo.position, self.hand_gizmo.wxyz = target[:3], target[3:]
        self._hand_sent = target
        self.app.set_hand_target(target)

    def _on_hand_gizmo(self, event: Any) -> None:
        self._dragging_hand = event.phase != "end"
        target = np.concatenate([np.asarray(event.target.position, float),
                                 np.asarray(event.target.wxyz, float)])
        self._hand_sent = target
        self.hand_xyz.value = tuple(round(float(v), 4) for v in target[:3])
        self.hand_rot.value = _euler(target[3:])
        if event.phase != "start":  # grabbing the gizmo moves nothing yet
            self._safe(self.app.set_hand_target, target)

    def _try_options(self) -> None:
        tries = self.tries.value
        if isinstance(tries, bool) or not float(tries).is_integer() or tries < 1:
            raise InvalidChoiceError("tries", tries, ["a whole number >= 1"])
        with self.app.lock:  # read by the session thread when "try it" starts
            self.app.session.tries, self.app.session.early_stop = int(tries), bool(self.early.value)

    def _reset(self) -> None:
        self.app.notice = self.app.reset_scene(int(self.pose_choice.value))
        self.app.refresh_panel()

    def _cloud(self) -> None:
        n = self.app.show_cloud()
        self.app.notice = f"point cloud of the overhead camera: {n} points"
        self.app.refresh_panel()

    # -- objects of the current world ------------------------------------------------------------
    def rebuild_objects(self) -> None:
        """(Re)create the object controls for the current World's movable bodies and hinges."""
        for w in self._object_widgets:
            w.remove()
        self._object_widgets, self._sliders = [], []
        app, gui = self.app, self.app.server.gui
        bodies, hinges = app.scene.free_bodies(), app.scene.hinges()
        with self.objects_folder:
            if not bodies and not hinges:
                self._object_widgets.append(gui.add_markdown("Nothing in this scene can be moved by hand."))
            self.hold = gui.add_checkbox("hold what I move", True,
                                         hint="held things stay where you put them; "
                                              "unticked they fall freely")
            self.hold.on_update(lambda e: None if self.hold.value or e.client is None
                                else self.app.release_objects())
            self._object_widgets.append(self.hold)
            self.object_choice = None
            if bodies:
                self.object_choice = gui.add_dropdown("object", tuple(b.name for b in bodies))
                self.object_choice.on_update(lambda _e: self._select_object())
                self.object_xyz = gui.add_vector3("object position (m)", (0.0, 0.0, 0.0), step=0.001)
                self.object_rot = gui.add_vector3("object rotation (deg)", (0.0, 0.0, 0.0), step=0.1)
                move = gui.add_button("move object to target")
                move.on_click(lambda _e: self._safe(self._move_from_inputs))
                self._object_widgets += [self.object_choice, self.object_xyz, self.object_rot, move]
            for h in hinges:
                scale = 180.0 / np.pi if h.angular else 1.0
                value = app.scene.hinge_value(h) * scale
                s = gui.add_slider(f"{h.name} ({'deg' if h.angular else 'm'})", h.low * scale, h.high * scale,
                                   1.0 if h.angular else 0.001, round(value, 3))
                # Only the teacher's moves: the refresh thread's own assignments call back too (client None).
                s.on_update(lambda e, h=h, s=s, k=scale: None if e.client is None else self._safe(
                    self.app.set_joint, h.name, s.value / k, self.hold.value))
                self._object_widgets.append(s)
                self._sliders.append((h, s, scale))
        self._object_sent = None
        self.object_gizmo.visible = bool(bodies)
        self._select_object()

    def _selected(self) -> FreeBody | None:
        if self.object_choice is None:
            return None
        return {b.name: b for b in self.app.scene.free_bodies()}.get(self.object_choice.value)

    def _select_object(self) -> None:
        body = self._selected()
        if body is not None:
            self._show_object_pose(self.app.scene.body_pose(body), force=True)

    def _show_object_pose(self, pose: np.ndarray, force: bool = False) -> None:
        if force or _moved(pose, self._object_sent, 5e-4):
            self.object_gizmo.position, self.object_gizmo.wxyz = pose[:3], pose[3:]
            self.object_xyz.value = tuple(round(float(v), 4) for v in pose[:3])
            self.object_rot.value = _euler(pose[3:])
            self._object_sent = pose

    def _move_from_inputs(self) -> None:
        body = self._selected()
        if body is not None:
            pose = _pose(self.object_xyz.value, self.object_rot.value)
            self.app.move_object(body.name, pose, self.hold.value)
            self._show_object_pose(pose, force=True)

    def _on_object_gizmo(self, event: Any) -> None:
        self._dragging_object = event.phase != "end"
        body = self._selected()
        if body is None:
            return
        pose = np.concatenate([np.asarray(event.target.position, float),
                               np.asarray(event.target.wxyz, float)])
        self._object_sent = pose
        self._safe(self.app.move_object, body.name, pose, self.hold.value)

    # -- refreshing ------------------------------------------------------------------------------
    def follow_world(self) -> None:
        """Gizmos follow what they control when the teacher is not moving it."""
        scene = self.app.scene
        if not scene.compliant and not self._dragging_hand:
            ee = scene.ee_pose()
            if _moved(ee, self._hand_sent, 5e-4):
                self.hand_gizmo.position, self.hand_gizmo.wxyz = ee[:3], ee[3:]
                self.hand_xyz.value = tuple(round(float(v), 4) for v in ee[:3])
                self.hand_rot.value = _euler(ee[3:])
                self._hand_sent = ee
        body = self._selected()
        if body is not None and not self._dragging_object and body.name not in scene.held:
            self._show_object_pose(scene.body_pose(body))
        for hinge, slider, scale in self._sliders:
            value = scene.hinge_value(hinge) * scale
            step = 1.0 if hinge.angular else 1e-3
            if hinge.name not in scene.held and abs(value - slider.value) > 0.5 * step:
                slider.value = round(value, 0 if hinge.angular else 3)

    def current_keyframes(self) -> list[tuple[str, np.ndarray]]:
        """(label, robot-frame pose) of the keyframes of the demonstration in progress, else of the last
        one."""
        return self.app.teaching.shown_keyframes()

    def refresh(self) -> None:
        app, s, teaching = self.app, self.app.session, self.app.teaching
        arm = "released" if app.scene.compliant else "held"
        mode = "goal-only" if s.mode is Mode.GOAL_ONLY else "kinesthetic"
        phrases = s.valid_phrases()
        valid = ", ".join(f"`{p}`" for p in phrases)
        for phrase, button in self.buttons.items():
            button.disabled = phrase not in phrases
        self.status.content = (f"**State:** {s.state.value} · **skill:** {s.skill or '(none yet)'} · "
                               f"**next demonstration:** {mode} · **arm:** {arm} · "
                               f"**demonstrations saved:** {teaching.n_saved}"
                               f"\n\n**Valid commands:** {valid}")
        fb = teaching.last_feedback
        lines = [] if fb is None else [f"{'✔' if fb.ok else '✘'} {fb.message}"]
        if app.notice:
            lines.append(f"*{app.notice}*")
        self.feedback.content = "\n\n".join(lines) or "Say or press \"let's begin the experiment\"."
        kfs = self.current_keyframes()
        labels = [f"{lab} {np.round(p[:3], 3).tolist()}" for lab, p in kfs]
        if labels != self._shown_keyframes:
            app.mirror.show_frames("keyframes", kfs, KEYFRAME_COLOUR)
            title = f"Keyframes of {'this' if s.keyframes else 'the last'} demonstration"
            self.keyframes.content = f"**{title}:**\n\n" + ("\n".join(f"- {lab}" for lab in
                                                                    labels) or "none yet")
            self._shown_keyframes = labels
        frames = teaching.learned_frames
        if id(frames) != self._shown_learned:
            app.mirror.show_frames("learned", frames, STATE_COLOUR, axes_length=0.04)
            self._shown_learned = id(frames)
        learned = (f"**Learned action states:** {len(frames)} (green frames)"
                   if frames else "**Learned action states:** not learned yet")
        verdict = f"\n\n**Last try:** {teaching.last_verdict}" if teaching.last_verdict else ""
        self.learned.content = learned + verdict
