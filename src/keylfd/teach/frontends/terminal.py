"""Text front end: a teaching session on the simulator, typed at a terminal or read from a script.

Lines are the 11 phrases of Table 1, keylfd's ``learn`` and ``try it``, or these
simulator actions (standing in for what the teacher does with their hands):

``move X Y Z QW QX QY QZ``
    Bring the end effector to this pose **in the object frame** (the scene's true
    object pose now): the teacher guides the released arm there (``guide``), or,
    when the arm is held, it moves there itself (``move_to``).  A move that ends
    farther than :data:`MOVE_TOLERANCE_M` or :data:`MOVE_TOLERANCE_DEG` from the
    pose (out of reach, blocked by the table or the object) fails: the arm is
    brought back to where it was, and no keyframe is marked until a move succeeds
    (or ``reset``), so no keyframe is recorded where the arm happened to stop.
``lid DEG``
    (close_box) The teacher turns the box's lid by hand to DEG degrees (0 = closed).
``reset [POSE]``
    Put the scene back to its start, with object pose 1, 2 or 3 (the paper's Fig. 6).
``wait SECONDS``
    Let the simulation run (things settle, a lid falls).
``help``, ``quit``
    Blank lines and ``#`` comments are ignored.

A line that could not be carried out prints ``✘ not done: <why>``.  A script
(:meth:`Frontend.run_script`) records those lines; :meth:`Frontend.script_problem`
says in one line what went wrong (failed lines, or a demonstration left open at
the end), and ``keylfd teach --script`` then exits with status 1.
"""

from __future__ import annotations

import math
import shlex
import sys
from collections.abc import Iterable
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from keylfd.execution import poses
from keylfd.errors import CommandError, DataError, KeylfdError
from keylfd.teach.names import printable
from keylfd.teach.phrases import Command, normalize, parse_command, suggest
from keylfd.teach.session import Feedback, Session, State

if TYPE_CHECKING:
    from keylfd.teach.frontends.simulation import SimulatedWorld

ACTIONS = ("move", "lid", "reset", "wait", "help", "quit")
#: A ``move`` fails when the end effector ends farther than this from the pose asked for.  Guided moves
#: end within about 6 mm even when the hand presses on the object (the close_box demonstrations).
MOVE_TOLERANCE_M = 0.02
MOVE_TOLERANCE_DEG = 10.0
#: Commands that mark a keyframe in these states (refused after a missed move).
_MARKING = frozenset({(State.READY, Command.START), *((State.DEMONSTRATING, c) for c in (
    Command.GO, Command.END, Command.CLOSE_HAND, Command.OPEN_HAND))})

HELP = """Say (type) the commands of the paper's Table 1:
  let's begin the experiment | release your arm | hold your arm | let's learn a new skill
  watch me do it | I will guide you | start here | go here | end here | close your hand | open your hand
keylfd's additions: learn | try it (up to --tries plans, resetting the scene after a failure;
  early stop unless --no-early-stop)
Simulator actions: move X Y Z QW QX QY QZ (object frame) | lid DEG | reset [POSE] | wait SECONDS | \
help | quit"""


class Frontend:
    """Runs lines (phrases or simulator actions) against a session on a simulated world."""

    def __init__(self, session: Session, sim: SimulatedWorld, out: TextIO | None = None):
        self.session, self.sim, self.out = session, sim, out
        if session.notify is None:
            session.notify = lambda message: self.say(f"  {message}")
        #: (line number, line, why) of every line that was not carried out.
        self.failures: list[tuple[int, str, str]] = []
        self.missed: str | None = None  # why the last move failed, until a move succeeds or a reset
        self._line_no, self._started_at = 0, 0

    def say(self, text: str) -> None:
        print(text, file=sys.stdout if self.out is None else self.out, flush=True)  # stdout as it is now

    def _fail(self, line: str, why: str) -> None:
        self.failures.append((self._line_no, line, why))
        self.say(f"✘ not done: {why}")

    def show(self, fb: Feedback, line: str = "") -> None:
        if fb.ok:
            self.say(f"ok: {fb.message}")
        else:
            self._fail(line or fb.command or "", fb.message)
            self.say("  valid now: " + " | ".join(fb.valid_commands))

    def run_line(self, line: str) -> bool:
        """Carry out one line; False after ``quit``."""
        line = line.split("#", 1)[0].strip()
        if not line:
            return True
        word = line.split()[0].lower()
        if word not in ACTIONS:
            return self._command(line)
        if word == "quit":
            return False
        if word == "help":
            self.say(HELP)
            return True
        try:
            self.say("ok: " + self._action(word, shlex.split(line)[1:]))
        except (KeylfdError, ValueError) as err:  # shlex: an unclosed quote
            self._fail(line, str(err))
        return True

    def _command(self, line: str) -> bool:
        state = self.session.state
        try:
            cmd = parse_command(line)
        except KeylfdError:
            cmd = None
        if cmd is None and (near := suggest(line.split()[0], ACTIONS)) in ACTIONS:
            self._fail(line, f"{normalize(line)!r} is not a command; did you mean {near!r}?")
            return True
        if cmd is not None and self.missed is not None and (state, cmd) in _MARKING:
            self._fail(line, f"{cmd.phrase!r} marks no keyframe: {self.missed}; move the arm again first")
            return True
        fb = self.session.handle(line)
        self.show(fb, line)
        if fb.ok and state is not State.DEMONSTRATING and self.session.state is State.DEMONSTRATING:
            self._started_at = self._line_no
        if fb.ok and fb.command == Command.TRY.phrase:
            # The simulator knows the ground truth the goal model only estimates.
            outcome = self.sim.world.outcome()
            self.say(f"  simulator: {'success' if outcome.success else 'failure'} ({outcome.reason})")
        return True

    def _action(self, word: str, args: list[str]) -> str:
        try:
            values = [float(a) for a in args]
        except ValueError:
            raise DataError(f"{word}: expected numbers, got {' '.join(args)!r}") from None
        if not all(math.isfinite(v) for v in values):
            raise DataError(f"{word}: values must be finite")
        world = self.sim.world
        if word == "move":
            if len(values) != 7:
                raise DataError("move: expected X Y Z QW QX QY QZ (7 numbers, object frame), "
                                f"got {len(values)}")
            return self._move(world, poses.object_to_robot(world.object_pose(),
                                                           poses.check_pose(np.array(values), "move pose")))
        if word == "lid":
            if len(values) != 1:
                raise DataError("lid: expected one angle in degrees")
            from keylfd.teach.frontends.simulation import set_lid  # the simulator: only when a lid turns

            return set_lid(world, values[0])
        if word == "reset":
            if self.session.state.value == "demonstrating":
                raise CommandError("reset: a demonstration is in progress (say end here first)")
            if len(values) > 1 or (values and values[0] not in (1, 2, 3)):
                raise DataError("reset: expected an optional object pose 1, 2 or 3")
            self.sim.reset(int(values[0]) if values else None)
            self.missed = None
            return f"scene reset (object pose {self.sim.pose}; the arm is held and the hand open)"
        if len(values) != 1 or not 0 <= values[0] <= 30:
            raise DataError("wait: expected seconds between 0 and 30")
        world.advance(values[0])
        return f"waited {values[0]:g} s"

    def _move(self, world: Any, target: np.ndarray) -> str:
        guided = bool(world.controller.compliant)
        before, q_before = world.ee_pose(), world.joint_positions()
        report = world.guide(target) if guided else world.move_to(target)
        dp, da = (float(v) for v in poses.pose_error(world.ee_pose(), target))
        how = "guided" if guided else "moved"
        if dp <= MOVE_TOLERANCE_M and math.degrees(da) <= MOVE_TOLERANCE_DEG:
            self.missed = None
            return (f"{how} the arm ({1000 * dp:.1f} mm, {math.degrees(da):.1f} deg from the pose; "
                    f"tracking error {1000 * report.max_position_error:.1f} mm)")
        # The teacher puts the arm back as it was (joint by joint: a pose out of reach leaves it stretched
        # where a straight line back may not be reachable), so the failed move changes nothing.
        world.controller.hold(q_before)
        world.advance(1.0)
        back = float(poses.pose_error(world.ee_pose(), before)[0])
        where = "it is back where it was" if back <= MOVE_TOLERANCE_M else \
            f"it could not be brought back (it is {1000 * back:.0f} mm from where it was)"
        self.missed = f"the last move missed its pose by {1000 * dp:.0f} mm, {math.degrees(da):.0f} deg"
        raise CommandError(f"move: the arm stopped {1000 * dp:.0f} mm and {math.degrees(da):.0f} deg "
                           f"from the pose (tolerance {1000 * MOVE_TOLERANCE_M:.0f} mm, "
                           f"{MOVE_TOLERANCE_DEG:.0f} deg: out of reach or blocked); {where}")

    def run_script(self, lines: Iterable[str]) -> str | None:
        """Run the lines until ``quit`` or their end; :meth:`script_problem` at the end."""
        for self._line_no, line in enumerate(lines, 1):
            self.say(f"> {printable(line.rstrip())}")
            if not self.run_line(line):
                break
        return self.script_problem()

    def script_problem(self) -> str | None:
        """One line on what went wrong in the lines run so far, None if nothing did."""
        problems = []
        if self.failures:
            n = len(self.failures)
            shown = ", ".join(f"{i} ({printable(line, 30)})" for i, line, _ in self.failures[:5])
            problems.append(f"{n} line{'s' if n > 1 else ''} not carried out: {shown}"
                            + (", ..." if n > 5 else "") + f" (first: {printable(self.failures[0][2], 200)})")
        if self.session.state is State.DEMONSTRATING:
            problems.append(f"the demonstration started at line {self._started_at} was not ended "
                            "(say 'end here'); it is recorded as abandoned")
        return "; ".join(problems) or None

    def listen(self, recognizer: Any) -> None:
        """Take the commands from the microphone (``Recognizer.listen``) until interrupted.

        Only the 11 spoken phrases exist here; speech that is not one of them is rejected and
        said to be so.  The simulator actions need typed lines (or a script).
        """
        self.say("listening; say the commands of Table 1 (Ctrl-C ends)")
        for heard in recognizer.listen():
            if heard.command is None:
                self.say("(not a command)")
                continue
            self.say(f"heard: {heard.command.phrase}")
            self.run_line(heard.command.phrase)

    def interactive(self) -> None:
        """Prompt for lines with readline completion until ``quit`` or end of input."""
        try:
            import readline
        except ImportError:  # pragma: no cover - no readline on this platform
            readline = None
        if readline is not None:
            words = sorted({c.phrase.lower() for c in Command} | set(ACTIONS))

            def complete(text: str, state: int) -> str | None:
                buf = normalize(readline.get_line_buffer())
                hits = [w for w in words if normalize(w).startswith(buf)]
                # Complete the whole phrase from where the current word starts.
                start = len(readline.get_line_buffer()) - len(text)
                return hits[state][start:] if state < len(hits) else None

            readline.set_completer_delims("")
            readline.set_completer(complete)
            readline.parse_and_bind("tab: complete")
        self.say(HELP)
        while True:
            try:
                line = input("keylfd> ")
            except EOFError:
                break
            if not self.run_line(line):
                break
