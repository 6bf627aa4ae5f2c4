"""The web teaching app: a Session on the simulated World, served as a viser page (``keylfd teach --web``).

The scene (:mod:`~keylfd.teach.web_scene`), the controls (:mod:`~keylfd.teach.web_gui`),
what the teacher moves by hand (:mod:`~keylfd.teach.web_objects`), uploaded speech
(:mod:`~keylfd.teach.web_speech`) and serving (:mod:`~keylfd.teach.web`, :mod:`~keylfd.teach.web_serve`,
the token gate :mod:`~keylfd.teach.web_gate`) live in their own modules.  A gizmo on the hand guides the
released arm with ``World.guide``; goal-only demonstrations move the objects themselves.

Threads
-------
viser runs GUI callbacks in a thread pool and the scene is refreshed by a
thread of its own at ``rate_hz``, so every use of the World goes through one
re-entrant lock.  Whatever touches the store (an sqlite3 connection belongs to
the thread that opened it) or the camera (an EGL context is current in one
thread only) runs on one "session thread": session commands, captures,
scene resets, closing.  The simulation is stepped in real time while something
happens (a command, a guiding move, an object moved) and for ``SETTLE_S``
seconds after, then it rests; the arm's own motions (guide, hand, try it)
are simulated by the World inside their calls.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from keylfd import poses
from keylfd.errors import InvalidChoiceError, SimulationError
from keylfd.sim import layout
from keylfd.teach import web_objects as objects
from keylfd.teach.frontend import reset_world_for_retry
from keylfd.teach.names import check_name
from keylfd.teach.phrases import Command
from keylfd.teach.session import Feedback, Session, State
from keylfd.teach.web import DEFAULT_PORT
from keylfd.teach.web_gate import check_host
from keylfd.teach.web_scene import learned_frames_seen
from keylfd.teach.web_serve import open_server, page_urls
from keylfd.teach.web_speech import UploadedSpeech

log = logging.getLogger(__name__)

#: Seconds of simulated time the world keeps being stepped after the last interaction.
SETTLE_S = 1.5


class _Current:
    """The World the app currently shows, for the Session (the World is rebuilt on a new skill or pose)."""

    def __init__(self, app: WebTeacher):
        self._app = app

    def __getattr__(self, name: str) -> Any:
        return getattr(self._app.world, name)


class WebTeacher:
    """A teaching session on the simulated robot, served as a web page.

    Parameters
    ----------
    db : str or path-like
        The session store (SQLite file, created if missing), used by the session thread only.
    teacher : str
    skills : sequence of str
        Skills of the session in order; scene names of :mod:`keylfd.sim.scenes`.
    pose : int
        Object pose (1, 2, 3) of the scene at start and after "reset scene".
    seed : int
        Seed of the first scene's jitter; every reset uses the next seed.
    host, port : str, int
        Address to serve on (port 0: any free port).
    allow_remote : bool
        Required for any host other than 127.0.0.1.
    token : str or None
        The token a remote client must present; None generates one (only with a remote host).
    rate_hz : float
        Scene refresh rate.
    session_options : dict, optional
        More keyword arguments for :class:`~keylfd.teach.session.Session` (``perceive``, ``learner``, ...).
    """

    def __init__(self, db: str | os.PathLike, *, teacher: str = "teacher", skills: tuple[str, ...] | list[str] = ("close_box",),
                 pose: int = 1, seed: int = 0, host: str = "127.0.0.1", port: int = DEFAULT_PORT,
                 allow_remote: bool = False, token: str | None = None, rate_hz: float = 15.0,
                 session_options: dict[str, Any] | None = None):
        from keylfd.sim.scenes import SCENES

        for s in skills:
            if s not in SCENES:
                raise InvalidChoiceError("skill of the web teaching UI", s, list(SCENES))
        token = check_host(host, allow_remote, token)
        check_name(teacher, "teacher")
        self.db, self.teacher, self.skills, self.store, self.n_saved = str(db), teacher, tuple(skills), None, 0
        self.pose, self.seed, self.n_resets = int(pose), int(seed), 0
        self.host, self.port, self.allow_remote, self.token = host, int(port), allow_remote, token
        self.rate_hz = float(rate_hz)
        # Where perception looks for the object at a demonstration's start: the scenes' table spot.
        self.session_options = {"near": np.array([*layout.OBJECT_CENTRE_XY, layout.TABLE_TOP_Z]),
                                "reset_scene": self._retry_reset, **(session_options or {})}
        self.lock = threading.RLock()
        self.world = self.server = self.gate = self.panel = None
        self.session: Session | None = None
        self.last_feedback: Feedback | None = None
        self.speech = UploadedSpeech()
        self.last_keyframes: list[tuple[str, np.ndarray]] = []
        self.learned_frames: list[tuple[str, np.ndarray]] = []
        self.last_verdict: str | None = None
        self.notice = ""
        self._hand_target: np.ndarray | None = None
        self.held = objects.Held()
        self._active_until = 0.0
        self._stop = threading.Event()
        self._busy = threading.Event()
        self._stop_done = False
        self._thread: threading.Thread | None = None
        self._worker = ThreadPoolExecutor(1, thread_name_prefix="keylfd-web-session")

    # -- lifecycle -------------------------------------------------------------------------
    def start(self) -> WebTeacher:
        """Build the world and the session, start serving and refreshing; returns self."""
        from keylfd.teach.web_gui import TeachingPanel
        from keylfd.teach.web_scene import SceneMirror

        try:
            self._start(TeachingPanel, SceneMirror)
        except BaseException:
            self.stop()
            raise
        return self

    def _start(self, panel: type, mirror: type) -> None:
        self.world = self._make_world(self.skills[0])
        self._in_session_thread(self._open_session)
        self.server, self.gate, self.port = open_server(self.host, self.port, self.token)
        # viser's share button would open a public tunnel through viser's relay server: never for a robot UI.
        self.server.gui.configure_theme(show_share_button=False)
        self.server.request_share_url = lambda verbose=True: None
        cam = self.server.initial_camera
        cam.up, cam.position, cam.look_at = (0.0, 0.0, 1.0), (1.5, -1.0, 0.9), (0.45, 0.0, 0.1)
        self.mirror = mirror(self.server.scene)
        with self.lock:
            self.mirror.build(self.world.model, self.world.data)
            self.panel = panel(self)
        self._thread = threading.Thread(target=self._run, daemon=True, name="keylfd-web-refresh")
        self._thread.start()

    @property
    def urls(self) -> list[str]:
        """Where to open the page (for a wildcard address: each name and address of this machine)."""
        return page_urls(self.host, self.port, self.token)

    @property
    def url(self) -> str:
        return self.urls[0]

    def stop(self) -> None:
        """Stop refreshing and serving; a demonstration in progress is recorded as abandoned."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)
        gate, server, self.gate, self.server = self.gate, self.server, None, None
        if gate is not None:
            gate.stop()
        if server is not None:
            server.stop()
        if not self._stop_done:
            self._stop_done = True
            self._in_session_thread(self._close_session)
            self._worker.shutdown(wait=True)

    def _in_session_thread(self, fn: Any, *args: Any) -> Any:
        """Run ``fn(*args)`` on the session thread (the only one that touches the store) and return its result."""
        return self._worker.submit(fn, *args).result()

    def _open_session(self) -> None:
        from keylfd.teach.store import Store

        self.store = Store(self.db, recover=True)
        try:
            self.session = Session(_Current(self), _Current(self), self.store, teacher=self.teacher,
                                   skills=self.skills, **self.session_options)
            self.session.notify = self._notify
        except BaseException:
            self.store.close()
            raise

    def _close_session(self) -> None:
        self.speech.close()
        with self.lock:
            if self.session is not None:
                self.session.close()
            if self.world is not None:
                self.world.close()
        if self.store is not None:
            self.store.close()

    def __enter__(self) -> WebTeacher:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- the world -------------------------------------------------------------------------
    def _make_world(self, skill: str) -> Any:
        from keylfd.sim.scenes import make_scene
        from keylfd.sim.world import World

        world = World(make_scene(skill, self.pose), seed=self.seed + self.n_resets)
        world.advance(0.3)  # let the objects come to rest on the table before the first look
        return world

    def reset_scene(self, pose: int | None = None) -> str:
        """A fresh scene of the current skill (next jitter seed, optionally another object pose)."""
        return self._in_session_thread(self._reset_scene, pose)

    def _reset_scene(self, pose: int | None) -> str:
        with self.lock:
            if self.session.state is State.DEMONSTRATING:
                return "cannot reset the scene during a demonstration (say \"end here\" first)"
            if pose is not None:
                self.pose = int(pose)
            self.n_resets += 1
            self._replace_world(self.session.skill or self.skills[0])
            return f"scene reset: {self.world.scene.name}, pose {self.pose}, seed {self.seed + self.n_resets}"

    def _replace_world(self, skill: str) -> None:
        compliant = bool(self.world.controller.compliant)
        closed = self.world.hand_opening() < self.world.arm.hand_open  # sum of both fingers < one open finger
        new = self._make_world(skill)
        # The teacher said "release your arm" / "close your hand" to the old world; the new arm keeps that.
        if closed:
            new.close_hand()
        new.set_compliant(compliant)
        self.world.close()
        self.world, self.held, self._hand_target = new, objects.Held(), None
        self.mirror.build(new.model, new.data)
        self.mirror.clear("cloud")
        if self.panel is not None:
            self.panel.rebuild_objects()

    def _retry_reset(self) -> str:
        """Between the tries of "try it" (session thread, lock held): the scene back to its start."""
        with self.lock:
            self.held, self._hand_target = objects.Held(), None
            return reset_world_for_retry(self.world)

    def _notify(self, message: str) -> None:
        self.notice = message
        self.refresh_panel()

    def _wake(self) -> None:
        self._active_until = time.monotonic() + SETTLE_S

    # -- what the GUI calls ------------------------------------------------------------------
    def command(self, text: str) -> Feedback:
        """Carry out one command of the session (as typed or from a button) and update the page."""
        fb = self._in_session_thread(self._command, text)
        self.refresh_panel()
        return fb

    def _command(self, text: str) -> Feedback:
        self._busy.set()
        try:
            return self._command_locked(text)
        finally:
            self._busy.clear()

    def _command_locked(self, text: str) -> Feedback:
        with self.lock:
            demo_id = self.session.demo_id
            fb = self.session.handle(text)
            self.notice = ""
            if fb.ok and fb.command == Command.NEW_SKILL.phrase and self.session.skill != self.world.scene.name:
                self._replace_world(self.session.skill)
            if fb.ok and fb.command == Command.END.phrase and demo_id is not None:
                self.last_keyframes = [(f"{i + 1} {k['command']}", k["ee_pose"] if "ee_pose" in k else k["box_pose"])
                                       for i, k in enumerate(self.store.keyframe_data(demo_id))]
            if fb.ok and fb.command == Command.LEARN.phrase:
                self.learned_frames = self._learned_frames()
            if fb.command == Command.TRY.phrase:
                # The simulator knows the ground truth the goal model only estimates.
                truth = self.world.outcome()
                self.last_verdict = fb.message + (f" — simulator: {'success' if truth.success else 'failure'} "
                                                  f"({truth.reason})" if fb.ok else "")
            if self.session.skill is not None:
                self.n_saved = self.store.count_demos(self.teacher, self.session.skill)
            self.last_feedback = fb  # last: whoever waits for the answer finds the page state updated
            self._wake()
        return fb

    def _learned_frames(self) -> list[tuple[str, np.ndarray]]:
        skill = self.session.learned.get(self.session.skill)
        if skill is None:
            return []
        frames, note = learned_frames_seen(skill, self.world, self.session_options.get("perceive"), self.session.near)
        self.notice = note or self.notice
        return frames

    def spoken(self, content: bytes, name: str) -> Feedback | None:
        """Carry out the command spoken in an uploaded WAV file; None (and a notice) when none is recognised."""
        return self._heard(self._in_session_thread(self.speech.recognize, content, name), name)

    def talk(self) -> Feedback | None:
        """Push-to-talk: record from the server's microphone and carry out the command heard."""
        return self._heard(self._in_session_thread(self.speech.record), "microphone")

    def _heard(self, phrase: str | None, source: str) -> Feedback | None:
        if phrase is not None:
            return self.command(phrase)
        self.notice = f"{source}: no command recognised"
        self.refresh_panel()
        return None

    def set_hand_target(self, pose: np.ndarray) -> None:
        """Where the teacher's hand moves the released arm's end effector (7,); applied by the refresh thread."""
        target = poses.check_pose(pose, "hand target")
        with self.lock:
            if not self.world.controller.compliant:
                self.notice = "the arm is held: say \"release your arm\" to guide it"
                self.refresh_panel()
                return
            self._hand_target = target
            self._wake()

    def move_object(self, name: str, pose: np.ndarray, hold: bool = True) -> None:
        """Put the free body ``name`` at ``pose`` (7,); while ``hold`` it stays there, else it falls freely."""
        with self.lock:
            self.held.move_object(self.world, name, pose, hold)
            self._wake()

    def set_joint(self, name: str, value: float, hold: bool = True) -> None:
        """Put the scene joint ``name`` at ``value`` (radians / metres)."""
        with self.lock:
            self.held.set_joint(self.world, name, value, hold)
            self._wake()

    def release_objects(self) -> None:
        """Let go of everything held by hand: physics takes over."""
        with self.lock:
            self.held.release()
            self._wake()

    def show_cloud(self) -> int:
        """Capture the camera's point cloud and show it; returns the number of points shown."""
        return self._in_session_thread(self._show_cloud)

    def _show_cloud(self) -> int:
        with self.lock:
            return self.mirror.show_cloud(self.world.capture().cloud)

    def refresh_panel(self) -> None:
        if self.panel is not None:
            with self.lock:
                self.panel.refresh()

    # -- the refresh thread ------------------------------------------------------------------
    def _tick(self, period: float) -> None:
        w = self.world
        target, self._hand_target = self._hand_target, None
        if target is not None and w.controller.compliant:
            short = not w.guide(target).reachable
            self.notice = "the hand stopped short of the target (out of reach)" if short else ""
            self.panel.refresh()
            self._wake()
        if time.monotonic() < self._active_until:
            for _ in range(max(1, int(round(period / w.control_dt)))):
                self.held.apply(w.model, w.data)
                w.advance(w.control_dt)
            self.held.apply(w.model, w.data)

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                if self._busy.is_set():
                    # A command is moving the arm (guide, hand, try it) while holding the lock:
                    # show the motion, reading the physics state only.
                    self.mirror.update(self.world.model, self.world.data)
                else:
                    with self.lock:
                        self._tick(period)
                        self.mirror.update(self.world.model, self.world.data)
                        self.panel.follow_world()
            except SimulationError as err:
                with self.lock:
                    self.notice = f"simulation error: {err} (press \"reset scene\")"
                    self.held, self._active_until = objects.Held(), 0.0
                self.refresh_panel()
            except Exception:  # noqa: BLE001 - the page must keep refreshing whatever one tick did
                log.exception("web UI refresh failed")
            self._stop.wait(max(0.0, period - (time.monotonic() - t0)))
