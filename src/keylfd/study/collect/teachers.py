"""Simulated naive teachers (paper Sec. 5): seeded profiles with their own habits, and their paths.

A teacher does not replay the scripted expert.  For a kinesthetic
demonstration they move the compliant arm along *their own continuous path*
through a sequence of salient moments (each moment a pose in the object frame,
shaped by the profile's habits and jittered by its pose noise) and mark only
some of those moments as keyframes.  The learner later splines straight
between the learned keyframe means, so a teacher who, say, dips low under the
lid and then arcs up over the box's back wall without marking the top of the
arc teaches a path that catches the wall: the failure comes from physics, not
from a script.

Habits (:class:`TeacherProfile`):

* how many keyframes they mark (``n_marks``, within 2..6) and which moments
  they find salient (``salience``: a preference order);
* pose noise (position and pitch);
* close_box: how low they reach behind the lid (``behind_z``) and how far
  their arc clears the box's back wall (``clearance``);
* touch: how high they lift between the blocks;
* pour: how far they tip the cup (``tilt_deg``) and whether they mark the
  moment the beans start to run (``tilting``) rather than the full tilt
  (the paper's "not enough downward rotation");
* where their hand is during goal-only demonstrations (``hand_size``,
  ``hand_height``) and how it sits on the arm during kinesthetic ones
  (``grip_height``): the hand is a visible slab with a forearm reaching out of
  the camera's view, so perception rejects it as an intruder but it occludes
  what lies below it;
* ``lean_over``: the object pose (1-3) at which the teacher leans right over
  the object at one goal-only keyframe (a slab for shoulder and upper body
  from over the object out of the view), hiding it (that demonstration is
  dropped, as two of the paper's were).

Frames: moments are built in the scene's own coordinates (box coordinates for
close_box, see :mod:`keylfd.sim.scenes.close_box`) and shifted into the object
frame exactly as :mod:`keylfd.sim.expert` does.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from keylfd.execution import poses
from keylfd.errors import InvalidChoiceError
from keylfd.sim.expert import DOWN, pitched_down
from keylfd.sim.scenes import close_box, pour
from keylfd.sim.scenes.touch import BLOCK, SPACING

#: Skills a teacher knows how to show (touch is the practice skill).
SKILLS: tuple[str, ...] = ("touch", "close_box", "pour")


@dataclass(frozen=True)
class TeacherProfile:
    """One simulated teacher's habits (lengths in metres, angles in degrees).

    Attributes
    ----------
    name : str
        "T1".."T8".
    n_marks : (int, int)
        Fewest and most keyframes marked in a kinesthetic demonstration (both in 2..6).
    goal_marks : (int, int)
        The same for goal-only demonstrations.
    salience : tuple of str
        Intermediate moments in the order this teacher finds them worth marking.
    position_noise, pitch_noise : float
        Standard deviations of the per-demonstration jitter of every moment.
    behind_z : float
        close_box: tool height (box coordinates, table = 0) behind the lid before pushing;
        below 0.15 (the back wall's top) is "under the lid".
    clearance : float
        close_box: height of the pushing arc above the back wall's top.
    pitch : float
        close_box: forward pitch of the fingers.
    lift : float
        touch: height above the blocks between touches.
    hand_size : (float, float)
        Half-lengths of the palm slab along its length and width.
    hand_height : float
        Height of the palm above what it pushes in goal-only demonstrations.
    grip_height : float
        Height above the end effector where the hand holds the arm (kinesthetic).
    lean_over : int or None
        Object pose at whose goal-only demonstration the teacher leans over the object once.
    retreat_x : float
        close_box: where (box x) the hand goes up to at the end; over the box it hides the lid.
    tilt_deg : float
        pour: how far the teacher tips the cup (the continuous path always passes ~55 % of it first).
    pour_salience : tuple of str
        pour: intermediate moments in the order this teacher marks them ("tilting" before
        "tilted" is the teacher who marks the tilt before the full tilt).
    """

    name: str
    n_marks: tuple[int, int]
    goal_marks: tuple[int, int]
    salience: tuple[str, ...]
    position_noise: float = 0.006
    pitch_noise: float = 2.0
    behind_z: float = 0.20
    clearance: float = 0.10
    pitch: float = 15.0
    lift: float = 0.06
    hand_size: tuple[float, float] = (0.08, 0.045)
    hand_height: float = 0.05
    grip_height: float = 0.25
    lean_over: int | None = None
    retreat_x: float = 0.18
    tilt_deg: float = 120.0
    pour_salience: tuple[str, ...] = ("tilted", "over", "upright", "tilting")

    def __post_init__(self) -> None:
        for field_name in ("n_marks", "goal_marks"):
            lo, hi = getattr(self, field_name)
            if not 2 <= lo <= hi <= 6:
                raise InvalidChoiceError(f"{self.name}: {field_name}", (lo, hi), ["2 <= min <= max <= 6"])


_CB = ("apex", "behind", "over", "press")  # shorthand: close_box intermediate moments
#: The eight teachers.  T1 marks only 2-3 keyframes (like the paper's participant 1); T2 and T7
#: reach under the lid and rarely mark the top of their arc; T4 leans over the box once.
PROFILES: tuple[TeacherProfile, ...] = (
    TeacherProfile("T1", (2, 3), (2, 3), ("behind", "over", "apex", "press"), position_noise=0.004,
                   behind_z=0.21, clearance=0.11, pour_salience=("tilted", "over", "upright", "tilting")),
    TeacherProfile("T2", (4, 5), (3, 5), ("behind", "over", "press", "apex"), behind_z=0.11, clearance=0.08,
                   position_noise=0.008, retreat_x=0.05),
    TeacherProfile("T3", (4, 6), (4, 5), ("apex", "behind", "over", "press"), behind_z=0.16, clearance=0.07,
                   position_noise=0.012, pitch_noise=4.0, tilt_deg=105.0,
                   pour_salience=("tilting", "over", "upright", "tilted")),
    TeacherProfile("T4", (5, 6), (4, 6), _CB, behind_z=0.19, clearance=0.10, lean_over=3,
                   hand_size=(0.09, 0.05)),
    TeacherProfile("T5", (4, 5), (3, 4), ("behind", "apex", "over", "press"), behind_z=0.13, clearance=0.06,
                   position_noise=0.010),
    TeacherProfile("T6", (5, 6), (4, 5), _CB, behind_z=0.22, clearance=0.12, position_noise=0.004,
                   retreat_x=0.22),
    TeacherProfile("T7", (4, 5), (3, 5), ("over", "behind", "press", "apex"), behind_z=0.10, clearance=0.09,
                   pitch=10.0, retreat_x=0.10, tilt_deg=110.0,
                   pour_salience=("over", "tilting", "upright", "tilted")),
    TeacherProfile("T8", (4, 6), (4, 6), ("apex", "over", "behind", "press"), behind_z=0.17, clearance=0.09,
                   position_noise=0.009, hand_size=(0.07, 0.04)),
)


def teachers(n: int = 8) -> tuple[TeacherProfile, ...]:
    """The first ``n`` (1..8) teacher profiles."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or not 1 <= n <= len(PROFILES):
        raise InvalidChoiceError("number of teachers", n, range(1, len(PROFILES) + 1))
    return PROFILES[: int(n)]


def teacher(name: str) -> TeacherProfile:
    for p in PROFILES:
        if p.name == name:
            return p
    raise InvalidChoiceError("teacher", name, [p.name for p in PROFILES])


# -- kinesthetic paths ------------------------------------------------------------------------


@dataclass(frozen=True)
class TeacherPath:
    """A teacher's continuous path through named moments, and which moments they mark.

    Attributes
    ----------
    names : tuple of str
        The moments in path order; the first is "start", the last the end of the demonstration.
    poses : array, shape (M, 7)
        The moments' end-effector poses, object frame (x, y, z, qw, qx, qy, qz).
    marked : tuple of int
        Indices of the marked moments, increasing, always including 0 and M - 1.
    """

    names: tuple[str, ...]
    poses: np.ndarray
    marked: tuple[int, ...]


def choose_marks(names: tuple[str, ...], salience: tuple[str, ...], n_range: tuple[int, int],
                 rng: np.random.Generator) -> tuple[int, ...]:
    """Which moments a teacher marks: the first and last, plus the most salient intermediate ones.

    The count is drawn uniformly in ``n_range`` (capped by the moments there are);
    the intermediate moments are taken in ``salience`` order.
    """
    n = int(rng.integers(n_range[0], n_range[1] + 1))
    inner = [names.index(s) for s in salience if s in names[1:-1]]
    chosen = sorted({0, len(names) - 1, *inner[: max(0, n - 2)]})
    return tuple(chosen)


def _jitter(profile: TeacherProfile, rng: np.random.Generator, n: int) -> tuple[np.ndarray, np.ndarray]:
    return rng.normal(0.0, profile.position_noise, (n, 3)), rng.normal(0.0, profile.pitch_noise, n)


def close_box_path(profile: TeacherProfile, rng: np.random.Generator) -> TeacherPath:
    """Behind the lid high, then low, an arc over the back wall pushing the lid, over the box, press, up."""
    top = close_box.SIZE[2]
    side = float(rng.choice([-1.0, 1.0])) * 0.04
    moments = [
        ("start", (-0.28, side, 0.45)),
        ("behind", (-0.27, 0.0, profile.behind_z)),
        ("apex", (-0.10, 0.0, top + profile.clearance)),
        ("over", (0.05, 0.0, 0.21)),
        ("press", (0.05, 0.0, 0.17)),
        ("retreat", (profile.retreat_x, 0.0, 0.38)),
    ]
    dp, dpitch = _jitter(profile, rng, len(moments))
    offset = close_box.object_offset()
    out = [poses.pose_from_parts(np.add(p, dp[i]) - offset, pitched_down(profile.pitch + dpitch[i]))
           for i, (_, p) in enumerate(moments)]
    names = tuple(m[0] for m in moments)
    return TeacherPath(names, np.array(out), choose_marks(names, profile.salience, profile.n_marks, rng))


def touch_path(profile: TeacherProfile, rng: np.random.Generator) -> TeacherPath:
    """Above the red block, down onto it, up, over to the blue block, down onto it, up."""
    top = BLOCK / 2
    x0, x1 = -SPACING / 2, SPACING / 2
    moments = [("start", (x0, 0, top + 0.10)), ("touch1", (x0, 0, top + 0.002)),
               ("up1", (x0, 0, top + profile.lift)), ("above2", (x1, 0, top + profile.lift)),
               ("touch2", (x1, 0, top + 0.002)), ("end", (x1, 0, top + 0.10))]
    dp, _ = _jitter(profile, rng, len(moments))
    dp[:, 2] = np.abs(dp[:, 2]) * np.array([1, -1, 1, 1, -1, 1])  # touches press a little deeper, never float
    out = [poses.pose_from_parts(np.add(p, dp[i]), DOWN) for i, (_, p) in enumerate(moments)]
    names = tuple(m[0] for m in moments)
    # Touching is what the practice is about: everyone marks the two touches.
    salience = ("touch1", "touch2", "up1", "above2")
    return TeacherPath(names, np.array(out),
                       choose_marks(names, salience, (4, max(4, profile.n_marks[1])), rng))


#: pour: the motion turns about the bowl's z by this much (as the expert's), tool point this high over the
#: bowl frame.
POUR_YAW_DEG = 90.0
POUR_HEIGHT = 0.17


def pour_path(profile: TeacherProfile, rng: np.random.Generator) -> TeacherPath:
    """Above and behind the bowl, over it, tipping, fully tipped, upright again, up (cup held by the hand)."""
    yaw = np.radians(POUR_YAW_DEG + rng.normal(0.0, profile.pitch_noise))
    tilt = profile.tilt_deg + rng.normal(0.0, 2.0 * profile.pitch_noise)
    behind = np.array([-np.cos(yaw), -np.sin(yaw), 0.0])
    over = np.array([0.0, 0.0, POUR_HEIGHT])
    above = behind * 0.08 + [0.0, 0.0, POUR_HEIGHT + 0.10]
    up = pour.upright_hand(yaw)
    moments = [("start", above, up), ("over", over, up),
               ("tilting", over, pour.pour_orientation(0.55 * tilt, yaw)),
               ("tilted", over, pour.pour_orientation(tilt, yaw)), ("upright", over, up), ("end", above, up)]
    dp, _ = _jitter(profile, rng, len(moments))
    out = [poses.pose_from_parts(p + dp[i], r) for i, (_, p, r) in enumerate(moments)]
    names = tuple(m[0] for m in moments)
    return TeacherPath(names, np.array(out), choose_marks(names, profile.pour_salience, profile.n_marks, rng))


def kinesthetic_path(profile: TeacherProfile, skill: str, rng: np.random.Generator) -> TeacherPath:
    """The teacher's path for one kinesthetic demonstration of ``skill``."""
    table = {"close_box": close_box_path, "touch": touch_path, "pour": pour_path}
    if skill not in table:
        raise InvalidChoiceError("skill a simulated teacher can demonstrate", skill, sorted(table))
    return table[skill](profile, rng)


# -- goal-only schedules --------------------------------------------------------------------


@dataclass(frozen=True)
class GoalSchedule:
    """What the teacher's own hand does in a goal-only demonstration.

    Attributes
    ----------
    values : array, shape (M,)
        close_box: lid angles in degrees the hand takes the lid through (rest -> 0);
        touch: the hand's fraction of the way through its motion.
    names : tuple of str
    marked : tuple of int
        Marked moments (first and last always).
    lean_at : int or None
        Marked moment at which the teacher leans over the object.
    poses : array, shape (M, 7), or None
        pour: the poses, bowl frame, of a hand holding the teacher's own cup as the robot holds its cup.
    """

    values: np.ndarray
    names: tuple[str, ...]
    marked: tuple[int, ...]
    lean_at: int | None = None
    poses: np.ndarray | None = None


def goal_schedule(profile: TeacherProfile, skill: str, pose: int, rng: np.random.Generator) -> GoalSchedule:
    """The moments of a goal-only demonstration and the ones marked."""
    if skill == "close_box":
        names = ("open", "lifted", "upright", "half", "low", "closed")
        values = np.array([close_box.REST_ANGLE_DEG, 100.0, 88.0, 50.0, 20.0, 0.0])
        values[1:-1] += rng.normal(0.0, 3.0, 4)
        salience = ("half", "upright", "low", "lifted")
    elif skill == "touch":
        names = ("start", "touch1", "between", "touch2", "end")
        values = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
        salience = ("touch1", "touch2", "between")
    elif skill == "pour":
        path = pour_path(replace(profile, pour_salience=("tilted", "over", "upright", "tilting")), rng)
        names = path.names
        marked = choose_marks(names, ("tilted", "over", "upright", "tilting"), profile.goal_marks, rng)
        lean = int(marked[1]) if profile.lean_over == pose and len(marked) > 2 else None
        return GoalSchedule(np.arange(len(names), dtype=float), names, marked, lean, path.poses)
    else:
        raise InvalidChoiceError("skill a simulated teacher can demonstrate", skill, SKILLS)
    marked = choose_marks(names, salience, profile.goal_marks, rng)
    lean = None
    if profile.lean_over == pose and len(marked) > 2:
        lean = int(marked[1 + int(rng.integers(len(marked) - 2))])
    return GoalSchedule(values, names, marked, lean)


# -- the hand in the simulated world ------------------------------------------------------------


def with_profile(profile: TeacherProfile, **changes) -> TeacherProfile:
    """A copy of a profile with some habits changed (e.g. for tests)."""
    return replace(profile, **changes)

