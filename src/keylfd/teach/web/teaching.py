"""The web app's teaching state: the session and its store, and what the page shows of them.

:class:`Teaching` owns the :class:`~keylfd.teach.session.Session` and the SQLite
:class:`~keylfd.teach.store.Store` (used by the app's session thread only), and keeps what the page
shows after each command: the last feedback, the keyframes of the last demonstration, the learned
action states and the last verdict of "try it".
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import Any

import numpy as np

from keylfd.robot import Camera, Robot
from keylfd.teach.names import check_name
from keylfd.teach.phrases import Command
from keylfd.teach.session import Feedback, Session
from keylfd.teach.web.mirror import learned_frames_seen


class Teaching:
    """One teacher's session on a store, and the page's record of it.

    Parameters
    ----------
    db : str or path-like
        The session store (SQLite file, created if missing).
    teacher : str
    skills : sequence of str
    options : dict
        Keyword arguments for :class:`~keylfd.teach.session.Session`.
    """

    def __init__(self, db: str | os.PathLike, teacher: str, skills: tuple[str, ...], options: dict[str, Any]):
        check_name(teacher, "teacher")
        self.db, self.teacher, self.skills, self.options = str(db), teacher, tuple(skills), options
        self.store: Any = None
        self.session: Session | None = None
        self.n_saved = 0
        self.last_feedback: Feedback | None = None
        self.last_keyframes: list[tuple[str, np.ndarray]] = []
        self.learned_frames: list[tuple[str, np.ndarray]] = []
        self.last_verdict: str | None = None

    def open(self, robot: Robot, camera: Camera, notify: Callable[[str], None]) -> None:
        """Open the store and begin the session (on the thread that will use the store)."""
        from keylfd.teach.store import Store

        self.store = Store(self.db, recover=True)
        try:
            self.session = Session(robot, camera, self.store, teacher=self.teacher, skills=self.skills,
                                   **self.options)
            self.session.notify = notify
        except BaseException:
            self.store.close()
            raise

    def close_session(self) -> None:
        """End the session (a demonstration in progress is recorded as abandoned)."""
        if self.session is not None:
            self.session.close()

    def close_store(self) -> None:
        if self.store is not None:
            self.store.close()

    def record(self, fb: Feedback, demo_id: int | None, scene: Any) -> str:
        """After the session handled a command (``demo_id``: its demonstration before): update what the
        page shows; ``scene`` is the :class:`~keylfd.teach.web.scene.LiveScene`.  Returns a note for the
        page ("" if none)."""
        session, note = self.session, ""
        if fb.ok and fb.command == Command.END.phrase and demo_id is not None:
            self.last_keyframes = [(f"{i + 1} {k['command']}",
                                    k["ee_pose"] if "ee_pose" in k else k["box_pose"])
                                   for i, k in enumerate(self.store.keyframe_data(demo_id))]
        if fb.ok and fb.command == Command.LEARN.phrase:
            self.learned_frames, note = self._learned_frames(scene)
        if fb.command == Command.TRY.phrase:
            # The simulator knows the ground truth the goal model only estimates.
            truth = scene.outcome()
            self.last_verdict = fb.message + (f" — simulator: {'success' if truth.success else 'failure'} "
                                              f"({truth.reason})" if fb.ok else "")
        if session.skill is not None:
            self.n_saved = self.store.count_demos(self.teacher, session.skill)
        self.last_feedback = fb  # last: whoever waits for the answer finds the page state updated
        return note

    def _learned_frames(self, scene: Any) -> tuple[list[tuple[str, np.ndarray]], str]:
        skill = self.session.learned.get(self.session.skill)
        if skill is None:
            return [], ""
        return learned_frames_seen(skill, scene, self.options.get("perceive"), self.session.near)

    def shown_keyframes(self) -> list[tuple[str, np.ndarray]]:
        """(label, robot-frame pose) of the keyframes of the demonstration in progress, else of the last
        one."""
        kfs = self.session.keyframes
        if not kfs:
            return list(self.last_keyframes)
        return [(f"{i + 1} {k.command}", k.ee_pose if k.ee_pose is not None else k.box_pose)
                for i, k in enumerate(kfs)]
