"""The teaching interaction as an explicit state machine (paper Table 1, Sec. 4.2 and 5.2).

States
------
``NOT_STARTED``
    Before "let's begin the experiment".
``IDLE``
    The experiment has begun, no skill chosen yet.  The arm can be released or
    held and the hand opened or closed.
``READY``
    A skill is chosen ("let's learn a new skill" takes the next skill of the
    session's list).  "watch me do it" / "I will guide you" choose the mode of
    the next demonstration (kinesthetic is the default, and the mode returns to
    kinesthetic after every demonstration, so each goal-only demonstration is
    asked for explicitly); "start here" begins a demonstration; ``learn`` and
    ``try it`` (keylfd's additions) learn the skill from its complete
    demonstrations and execute it (stopping early and retrying other plans, see
    :mod:`keylfd.teach.trial`).
``DEMONSTRATING``
    Between "start here" and "end here".  "go here" marks a keyframe; "close /
    open your hand" act on the gripper and mark a keyframe; "end here" marks
    the last keyframe and commits the demonstration atomically to the store.

A command that :data:`TRANSITIONS` does not list for the current state changes
nothing and returns a :class:`Feedback` that says why and lists the valid
commands.  A command whose action fails (perception finds no object, no
further skill, nothing learned yet) also changes nothing and says why.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from keylfd.errors import CommandError, InvalidChoiceError, KeylfdError
from keylfd.robot import Camera, Robot
from keylfd.teach.capture import CapturedKeyframe, Perceive, capture_keyframe
from keylfd.teach.names import check_name
from keylfd.teach.phrases import Command, normalize, parse_command, suggest
from keylfd.teach.speech.voice import Speaker
from keylfd.teach.states import TRANSITIONS, Mode, State, valid_commands, why_invalid

log = logging.getLogger(__name__)


def seeded_learner(seed: int | None) -> Callable[[Any], Any]:
    """The ``learner`` of a front end's Session: ``demos -> Skill.learn(demos, random_state=seed)``."""

    def learn(demos: Any) -> Any:
        from keylfd.skill import Skill  # the learner, imported when first used

        return Skill.learn(demos, random_state=seed)

    return learn


@dataclass(frozen=True)
class Feedback:
    """The session's answer to one command.

    Attributes
    ----------
    ok : bool
        Whether the command was carried out.
    message : str
        What happened, or why nothing did.
    valid_commands : tuple of str
        Phrases valid in the state after the command.
    state : str
        That state's name.
    command : str or None
        Canonical phrase of the command, None if the text was no command.
    """

    ok: bool
    message: str
    valid_commands: tuple[str, ...]
    state: str
    command: str | None = None


class Session:
    """One teacher's teaching session on a robot.

    Parameters
    ----------
    robot : keylfd.robot.Robot
        ``set_compliant``, ``ee_pose``, ``close_hand``, ``open_hand``
        (and ``follow`` for trying a skill).
    camera : keylfd.robot.Camera
        ``capture() -> Capture`` (with a ``cloud``).
    store : keylfd.teach.store.Store
        Where demonstrations and the event log go.
    teacher : str
        The teacher's name.
    skills : sequence of str
        The skills "let's learn a new skill" moves through, in order.
    perceive : callable, optional
        ``perceive(cloud, near=None) -> Percept``; default ``keylfd.perception.perceive``.
    learner : callable, optional
        ``learner(demoset) -> skill``; default ``keylfd.skill.Skill.learn``.
    trier : callable, optional
        ``trier(skill, robot, camera, perceive, near=..., tries=..., progress=..., early_stop_note=...,
        reset=..., on_try=..., random_state=...)`` executes a learned skill (retrying after a
        failure) and returns the outcome, whose ``str`` is said; default
        :func:`keylfd.teach.trial.try_skill`.
    speaker : Speaker, optional
        Spoken feedback; default none (silent).
    near : array, shape (3,), optional
        Where the object of attention is expected (robot frame), for perception at a
        demonstration's first keyframe; later keyframes use the first keyframe's object.
    tries : int
        "try it" tries at most this many plans, retrying after a monitored failure.
    early_stop : bool
        Whether "try it" stops the arm as soon as the goal model's running score falls below
        its progress threshold (learned with the skill from >= 3 goal demonstrations).
    reset_scene : callable, optional
        ``reset_scene() -> message`` puts the scene back before a retry (a simulator resets its
        world); default: the arm returns to its start pose.
    progress_learner : callable, optional
        ``(demoset, skill) -> (ProgressThreshold or None, note)``; default ``trial.learn_progress``.
    random_state : int, optional
        Seeds the sampled plans of retries.
    clock : callable, optional
        ``clock() -> float``, the time (Unix seconds) a keyframe is stamped with; default the
        wall clock.  A replayed recording (:mod:`keylfd.ros`) gives the recording's time.

    ``notify(message)``, when a front end sets it, shows each try of "try it" as it happens
    (the message is spoken as well).
    """

    def __init__(self, robot: Robot, camera: Camera, store: Any, *, teacher: str = "teacher",
                 skills: tuple[str, ...] | list[str] = ("close_box",), perceive: Perceive | None = None,
                 learner: Callable[[Any], Any] | None = None,
                 trier: Callable[..., str] | None = None, speaker: Speaker | None = None,
                 near: np.ndarray | None = None, tries: int = 3, early_stop: bool = True,
                 reset_scene: Callable[[], str | None] | None = None,
                 progress_learner: Callable[[Any, Any], tuple[Any, str]] | None = None,
                 random_state: int | None = 0, clock: Callable[[], float] | None = None):
        if not skills:
            raise InvalidChoiceError("skills", skills, ["a non-empty list of skill names"])
        self.robot, self.camera, self.store = robot, camera, store
        self.teacher = check_name(teacher, "teacher")
        self.skills = tuple(check_name(s, "skill") for s in skills)
        self._perceive = perceive
        self._learner = learner
        self._trier = trier
        self.speaker = speaker or Speaker(enabled=False)
        self.near = None if near is None else np.asarray(near, dtype=np.float64)
        self.tries, self.early_stop = tries, bool(early_stop)
        self._reset_scene, self._progress_learner = reset_scene, progress_learner
        self._rng = np.random.default_rng(random_state)
        self._clock = clock
        self.progress: dict[str, tuple[Any, str]] = {}
        self._learned_from: dict[str, Any] = {}
        self.notify: Callable[[str], None] | None = None
        self.state = State.NOT_STARTED
        self.mode = Mode.KINESTHETIC
        self.skill_index = -1
        self.learned: dict[str, Any] = {}
        self.keyframes: list[CapturedKeyframe] = []
        self.demo_id: int | None = None
        #: Store id of the demonstration the last "end here" saved (e.g. to record its outcome).
        self.last_demo_id: int | None = None
        self.session_id = store.begin_session(teacher)

    # -- queries -------------------------------------------------------------------------
    @property
    def skill(self) -> str | None:
        return self.skills[self.skill_index] if self.skill_index >= 0 else None

    @property
    def object_pose(self) -> np.ndarray | None:
        return self.keyframes[0].box_pose if self.keyframes else None

    def valid_phrases(self) -> tuple[str, ...]:
        return tuple(c.phrase for c in valid_commands(self.state))

    # -- the one entry point ---------------------------------------------------------------
    def handle(self, text: str) -> Feedback:
        """Carry out one typed or recognised command and say what happened."""
        try:
            cmd = parse_command(text)
        except InvalidChoiceError:
            hint = f"; did you mean {near!r}?" if (near := suggest(text)) else ""
            return self._reply(False, f"{normalize(text)!r} is not a command{hint}", None, self.state)
        before = self.state
        after = TRANSITIONS.get((before, cmd))
        if after is None:
            return self._reply(False, f"cannot {cmd.phrase!r} now: {why_invalid(before, cmd)}", cmd, before)
        try:
            message = getattr(self, f"_do_{cmd.name.lower()}")()
        except KeylfdError as err:
            return self._reply(False, f"{cmd.phrase!r} failed: {err}", cmd, before)
        self.state = after
        return self._reply(True, message, cmd, before)

    def _reply(self, ok: bool, message: str, cmd: Command | None, before: State) -> Feedback:
        fb = Feedback(ok, message, self.valid_phrases(), self.state.value, cmd.phrase if cmd else None)
        # Info, refusals too: the front end shows the feedback; a warning would print it again on stderr.
        log.info("%s -> %s [%s] %s", before.value, self.state.value, fb.command, message)
        self.store.log_event(self.session_id, before.value, self.state.value, fb.command, ok, message)
        self.speaker.say(message)
        return fb

    def abandon(self, reason: str = "abandoned") -> Feedback:
        """Give up the demonstration in progress (e.g. it went wrong): recorded as abandoned, never learned.

        Not one of the spoken commands (the paper has none for it); front ends and scripted
        studies use it.  Back to READY with the default (kinesthetic) mode.
        """
        before = self.state
        if before is not State.DEMONSTRATING:
            return self._reply(False, f"cannot abandon: no demonstration is in progress ({reason})", None,
                               before)
        if self.demo_id is not None:
            self.store.abandon_demo(self.demo_id, reason)
        self.demo_id, self.keyframes = None, []
        self.state, self.mode = State.READY, Mode.KINESTHETIC
        return self._reply(True, f"demonstration abandoned: {reason}", None, before)

    def close(self) -> None:
        """End the session; a demonstration still in progress is recorded as abandoned."""
        if self.state is State.DEMONSTRATING:
            self.abandon("session closed")
        self.speaker.stop()

    # -- actions: each returns the success message or raises KeylfdError, changing nothing --
    def _do_begin(self) -> str:
        return "the experiment has begun"

    def _do_release_arm(self) -> str:
        self.robot.set_compliant(True)
        return "arm released (compliant)"

    def _do_hold_arm(self) -> str:
        self.robot.set_compliant(False)
        return "arm held (position control)"

    def _hand(self, close: bool) -> str:
        (self.robot.close_hand if close else self.robot.open_hand)()
        what = "hand closed" if close else "hand opened"
        if self.state is not State.DEMONSTRATING:
            return what
        try:
            n = self._mark(Command.CLOSE_HAND if close else Command.OPEN_HAND)
        except KeylfdError as err:
            # The gripper moved but the keyframe could not be taken; say so rather than hide it.
            raise type(err)(f"{what}, but keyframe not recorded: {err}") from err
        return f"{what}, keyframe {n}"

    def _do_close_hand(self) -> str:
        return self._hand(True)

    def _do_open_hand(self) -> str:
        return self._hand(False)

    def _do_new_skill(self) -> str:
        if self.skill_index + 1 >= len(self.skills):
            raise CommandError(f"no skill left to learn; this session's skills are {', '.join(self.skills)}")
        self.skill_index += 1
        self.mode = Mode.KINESTHETIC
        return f"learning a new skill: {self.skill}"

    def _do_watch(self) -> str:
        self.mode = Mode.GOAL_ONLY
        return "next demonstration is goal-only: show me, say start here"

    def _do_guide(self) -> str:
        self.mode = Mode.KINESTHETIC
        return "next demonstration is kinesthetic: guide my arm, say start here"

    def _mark(self, cmd: Command) -> int:
        kf = capture_keyframe(self.robot, self.camera, self._perceiver(), command=cmd.phrase,
                              kinesthetic=self.mode is Mode.KINESTHETIC, object_pose=self.object_pose,
                              near=self.near, now=None if self._clock is None else self._clock())
        self.keyframes.append(kf)
        log.info("keyframe %d of %s demonstration (%s)", len(self.keyframes), self.mode.value, cmd.phrase)
        return len(self.keyframes)

    def _do_start(self) -> str:
        self.keyframes = []
        try:
            self._mark(Command.START)
            self.demo_id = self.store.start_demo(self.session_id, self.teacher, self.skill, self.mode.value)
        except BaseException:
            self.keyframes = []
            raise
        return f"{self.mode.value.replace('_', '-')} demonstration started, keyframe 1"

    def _do_go(self) -> str:
        return f"keyframe {self._mark(Command.GO)}"

    def _do_end(self) -> str:
        n = self._mark(Command.END)
        try:
            self.store.commit_demo(self.demo_id, self.keyframes)
        except BaseException:
            self.keyframes.pop()
            raise
        done = self.store.count_demos(self.teacher, self.skill)
        self.last_demo_id = self.demo_id
        self.keyframes, self.demo_id = [], None
        self.mode = Mode.KINESTHETIC
        return f"demonstration saved with {n} keyframes ({done} for {self.skill})"

    def _do_learn(self) -> str:
        demos = self.store.to_demoset(teacher=self.teacher, skill=self.skill)
        learner = self._learner
        if learner is None:
            from keylfd.skill import Skill

            learner = Skill.learn
        self.learned[self.skill] = learner(demos)
        self._learned_from[self.skill] = demos
        self.progress.pop(self.skill, None)
        early = f"; {self._early_stop()[1]}" if self.early_stop else ""
        return f"learned {self.skill} from {len(demos)} demonstrations{early}"

    def _early_stop(self) -> tuple[Any, str]:
        """(progress thresholds or None, note) of the current skill; fitted once, when first needed."""
        if self.skill not in self.progress:
            fit = self._progress_learner
            if fit is None:
                from keylfd.teach.trial import learn_progress

                fit = learn_progress
            self.progress[self.skill] = fit(self._learned_from[self.skill], self.learned[self.skill])
        return self.progress[self.skill]

    def _do_try(self) -> str:
        if self.skill not in self.learned:
            raise CommandError(f"{self.skill} is not learned yet (say learn first)")
        trier = self._trier
        if trier is None:
            from keylfd.teach.trial import try_skill

            trier = try_skill
        progress, note = self._early_stop() if self.early_stop else (None, "early stop off")
        outcome = trier(self.learned[self.skill], self.robot, self.camera, self._perceiver(), near=self.near,
                        tries=self.tries, progress=progress, early_stop_note=note, reset=self._reset_scene,
                        on_try=self._tried, random_state=self._rng)
        return f"tried {self.skill}: {outcome}"

    def _tried(self, i: int, result: Any, retrying: bool) -> None:
        """Feedback after each try of "try it", while the command is still running."""
        message = f"try {i + 1} of {self.tries}: {result}" + ("; resetting the scene for another plan"
                                                               if retrying else "")
        log.info("%s", message)
        if self.notify is not None:
            self.notify(message)
        self.speaker.say(message)

    def _perceiver(self) -> Perceive:
        if self._perceive is None:
            from keylfd.perception import perceive

            self._perceive = perceive
        return self._perceive
