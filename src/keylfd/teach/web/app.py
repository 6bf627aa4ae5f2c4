"""The web teaching app: a Session on the simulated World, served as a viser page (``keylfd teach --web``).

:class:`WebTeacher` only wires the parts together and runs their threads: the teaching state (the
session and its store, :mod:`~keylfd.teach.web.teaching`), the simulated scene
(:mod:`~keylfd.teach.web.scene`), the page's controls (:mod:`~keylfd.teach.web.panel`), the scene
mirror (:mod:`~keylfd.teach.web.mirror`), uploaded speech (:mod:`~keylfd.teach.web.speech`) and serving
(:mod:`~keylfd.teach.web.serve`, the token gate :mod:`~keylfd.teach.web.gate`).  A gizmo on the hand
guides the released arm with ``World.guide``; goal-only demonstrations move the objects themselves.

Threads
-------
viser runs GUI callbacks in a thread pool and the scene is refreshed by a
thread of its own at ``rate_hz``, so every use of the World goes through one
re-entrant lock.  Whatever touches the store (an sqlite3 connection belongs to
the thread that opened it) or the camera (an EGL context is current in one
thread only) runs on one "session thread": session commands, captures,
scene resets, closing.  The simulation is stepped in real time while something
happens (a command, a guiding move, an object moved) and for
:data:`~keylfd.teach.web.scene.SETTLE_S` seconds after, then it rests; the arm's own motions
(guide, hand, try it) are simulated by the World inside their calls.
"""

from __future__ import annotations

import logging
import os
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from keylfd.errors import SimulationError
from keylfd.teach.frontends import simulation as sim
from keylfd.teach.phrases import Command
from keylfd.teach.session import Feedback, Session, State
from keylfd.teach.web.gate import check_host
from keylfd.teach.web.scene import LiveScene
from keylfd.teach.web.serve import DEFAULT_PORT, open_server, page_urls
from keylfd.teach.web.speech import UploadedSpeech
from keylfd.teach.web.teaching import Teaching

log = logging.getLogger(__name__)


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

    Attributes
    ----------
    teaching : keylfd.teach.web.teaching.Teaching
        The session, its store and what the page shows of them.
    scene : keylfd.teach.web.scene.LiveScene
        The simulated World (after :meth:`start`).
    notice : str
        The page's note on the last thing done (a mistake, a try of "try it", a reset).
    """

    def __init__(self, db: str | os.PathLike, *, teacher: str = "teacher",
                 skills: tuple[str, ...] | list[str] = ("close_box",), pose: int = 1, seed: int = 0,
                 host: str = "127.0.0.1", port: int = DEFAULT_PORT, allow_remote: bool = False,
                 token: str | None = None, rate_hz: float = 15.0,
                 session_options: dict[str, Any] | None = None):
        sim.check_skills(skills)
        token = check_host(host, allow_remote, token)
        options = {"near": sim.TABLE_SPOT.copy(), "reset_scene": self._retry_reset, **(session_options or {})}
        self.teaching = Teaching(db, teacher, tuple(skills), options)
        self.skills, self.pose, self.seed = tuple(skills), int(pose), int(seed)
        self.host, self.port, self.allow_remote, self.token = host, int(port), allow_remote, token
        self.rate_hz = float(rate_hz)
        self.lock = threading.RLock()
        self.scene: LiveScene | None = None
        self.server = self.gate = self.panel = self.mirror = None
        self.speech = UploadedSpeech()
        self.notice = ""
        self._stop = threading.Event()
        self._busy = threading.Event()
        self._stop_done = False
        self._thread: threading.Thread | None = None
        self._worker = ThreadPoolExecutor(1, thread_name_prefix="keylfd-web-session")

    @property
    def world(self) -> Any:
        """The simulated World shown now (rebuilt on a new skill or a reset)."""
        return self.scene.world

    @property
    def session(self) -> Session | None:
        return self.teaching.session

    # -- lifecycle -------------------------------------------------------------------------
    def start(self) -> WebTeacher:
        """Build the world and the session, start serving and refreshing; returns self."""
        from keylfd.teach.web.mirror import SceneMirror
        from keylfd.teach.web.panel import TeachingPanel

        try:
            self._start(TeachingPanel, SceneMirror)
        except BaseException:
            self.stop()
            raise
        return self

    def _start(self, panel: type, mirror: type) -> None:
        self.scene = LiveScene(self.skills[0], self.pose, self.seed)
        self._in_session_thread(self.teaching.open, _Current(self), _Current(self), self._notify)
        self.server, self.gate, self.port = open_server(self.host, self.port, self.token)
        # viser's share button would open a public tunnel through viser's relay server: never for a robot UI.
        self.server.gui.configure_theme(show_share_button=False)
        self.server.request_share_url = lambda verbose=True: None
        cam = self.server.initial_camera
        cam.up, cam.position, cam.look_at = (0.0, 0.0, 1.0), (1.5, -1.0, 0.9), (0.45, 0.0, 0.1)
        self.mirror = mirror(self.server.scene)
        with self.lock:
            self.mirror.build(self.scene.geometry(), *self.scene.body_poses())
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
            self._in_session_thread(self._close)
            self._worker.shutdown(wait=True)

    def _in_session_thread(self, fn: Any, *args: Any) -> Any:
        """Run ``fn(*args)`` on the session thread (the only one that touches the store) and return its
        result."""
        return self._worker.submit(fn, *args).result()

    def _close(self) -> None:
        self.speech.close()
        with self.lock:
            self.teaching.close_session()
            if self.scene is not None:
                self.scene.close()
        self.teaching.close_store()

    def __enter__(self) -> WebTeacher:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # -- the scene -------------------------------------------------------------------------
    def reset_scene(self, pose: int | None = None) -> str:
        """A fresh scene of the current skill (next jitter seed, optionally another object pose)."""
        return self._in_session_thread(self._reset_scene, pose)

    def _reset_scene(self, pose: int | None) -> str:
        with self.lock:
            if self.session.state is State.DEMONSTRATING:
                return "cannot reset the scene during a demonstration (say \"end here\" first)"
            message = self.scene.reset(self.session.skill or self.skills[0], pose)
            self._scene_rebuilt()
            return message

    def _scene_rebuilt(self) -> None:
        self.mirror.build(self.scene.geometry(), *self.scene.body_poses())
        self.mirror.clear("cloud")
        if self.panel is not None:
            self.panel.rebuild_objects()

    def _retry_reset(self) -> str:
        """Between the tries of "try it" (session thread, lock held): the scene back to its start."""
        with self.lock:
            return self.scene.retry_reset()

    def _notify(self, message: str) -> None:
        self.notice = message
        self.refresh_panel()

    # -- what the GUI calls ------------------------------------------------------------------
    def command(self, text: str) -> Feedback:
        """Carry out one command of the session (as typed or from a button) and update the page."""
        fb = self._in_session_thread(self._command, text)
        self.refresh_panel()
        return fb

    def _command(self, text: str) -> Feedback:
        self._busy.set()
        try:
            with self.lock:
                demo_id = self.session.demo_id
                fb = self.session.handle(text)
                self.notice = ""
                if fb.ok and fb.command == Command.NEW_SKILL.phrase and self.session.skill != self.scene.name:
                    self.scene.replace(self.session.skill)
                    self._scene_rebuilt()
                self.notice = self.teaching.record(fb, demo_id, self.scene) or self.notice
                self.scene.wake()
            return fb
        finally:
            self._busy.clear()

    def spoken(self, content: bytes, name: str) -> Feedback | None:
        """Carry out the command spoken in an uploaded WAV file; None (and a notice) when none is
        recognised."""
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
        """Where the teacher's hand moves the released arm's end effector (7,); applied by the refresh
        thread."""
        with self.lock:
            if not self.scene.set_hand_target(pose):
                self.notice = "the arm is held: say \"release your arm\" to guide it"
                self.refresh_panel()

    def move_object(self, name: str, pose: np.ndarray, hold: bool = True) -> None:
        """Put the free body ``name`` at ``pose`` (7,); while ``hold`` it stays there, else it falls
        freely."""
        with self.lock:
            self.scene.move_object(name, pose, hold)

    def set_joint(self, name: str, value: float, hold: bool = True) -> None:
        """Put the scene joint ``name`` at ``value`` (radians / metres)."""
        with self.lock:
            self.scene.set_joint(name, value, hold)

    def release_objects(self) -> None:
        """Let go of everything held by hand: physics takes over."""
        with self.lock:
            self.scene.release()

    def show_cloud(self) -> int:
        """Capture the camera's point cloud and show it; returns the number of points shown."""
        return self._in_session_thread(self._show_cloud)

    def _show_cloud(self) -> int:
        with self.lock:
            return self.mirror.show_cloud(self.scene.capture().cloud)

    def refresh_panel(self) -> None:
        if self.panel is not None:
            with self.lock:
                self.panel.refresh()

    # -- the refresh thread ------------------------------------------------------------------
    def _mirror_update(self) -> None:
        self.mirror.update(self.scene.key, *self.scene.body_poses(), self.scene.geometry)

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        while not self._stop.is_set():
            t0 = time.monotonic()
            try:
                if self._busy.is_set():
                    # A command is moving the arm (guide, hand, try it) while holding the lock:
                    # show the motion, reading the physics state only.
                    self._mirror_update()
                else:
                    with self.lock:
                        notice = self.scene.tick(period)
                        if notice is not None:
                            self.notice = notice
                            self.panel.refresh()
                        self._mirror_update()
                        self.panel.follow_world()
            except SimulationError as err:
                with self.lock:
                    self.notice = f"simulation error: {err} (press \"reset scene\")"
                    self.scene.let_go()
                self.refresh_panel()
            except Exception:  # noqa: BLE001 - the page must keep refreshing whatever one tick did
                log.exception("web UI refresh failed")
            self._stop.wait(max(0.0, period - (time.monotonic() - t0)))
