"""The data model: keyframes, demonstrations and demonstration sets (paper Sec. 3, 4.4).

A teacher marks keyframes; at each one keylfd records an **action keyframe**
(the end-effector pose in the object frame, array shape (7,): x, y, z, qw, qx,
qy, qz) and a **goal keyframe** (a vector of perceptual features, 43-D in this
project, any D in the core).  A goal-only demonstration has goal keyframes only.

File format (``DemoSet.save``): one ``.npz`` (read with ``allow_pickle=False``)
holding a JSON manifest (format ``"keylfd.demoset"``, version, per
demonstration its kind, teacher, skill, object pose and metadata, and a SHA-256
of the arrays) and, for demonstration *j*, ``goal_j`` (T_j, D) and, for a
kinesthetic one, ``action_j`` (T_j, 7).  Written atomically.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from keylfd.execution import poses
from keylfd.data.container import read_container, write_container
from keylfd.errors import DataError, FormatError, InvalidChoiceError

Kind = Literal["kinesthetic", "goal_only"]
KINDS: tuple[str, ...] = ("kinesthetic", "goal_only")

DEMOSET_FORMAT = "keylfd.demoset"
DEMOSET_VERSION = 1


def _one_pose(value: np.ndarray, name: str) -> np.ndarray:
    """One checked pose, shape (7,), read-only (a frozen keyframe or demonstration keeps it)."""
    pose = poses.check_pose(value, name)
    if pose.ndim != 1:
        raise DataError(f"{name}: expected one pose of shape (7,), got {pose.shape}")
    pose.setflags(write=False)
    return pose


@dataclass(frozen=True, eq=False)
class Keyframe:
    """One keyframe: the action part (or ``None``) and the goal part.

    Parameters
    ----------
    action : array, shape (7,), or None
        End-effector pose in the object frame: x, y, z, qw, qx, qy, qz (unit
        quaternion, stored normalised).  ``None`` in a goal-only demonstration.
    goal : array, shape (D,)
        Goal-space vector (perceptual features of the object of attention).
    """

    action: np.ndarray | None
    goal: np.ndarray

    def __post_init__(self) -> None:
        goal = np.array(self.goal, dtype=np.float64)
        if goal.ndim != 1 or goal.size == 0:
            raise DataError(f"goal: expected a vector of shape (D,) with D > 0, got shape {goal.shape}")
        if not np.isfinite(goal).all():
            bad = int(np.flatnonzero(~np.isfinite(goal))[0])
            raise DataError(f"goal: feature {bad} is {goal[bad]} (expected finite values)")
        goal.setflags(write=False)
        object.__setattr__(self, "goal", goal)
        if self.action is not None:
            object.__setattr__(self, "action", _one_pose(self.action, "action"))


@dataclass(frozen=True, eq=False)
class Demonstration:
    """An ordered sequence of keyframes with who/what/where it was recorded.

    Parameters
    ----------
    keyframes : sequence of Keyframe
        At least one.  All actions present (``kind="kinesthetic"``) or all
        ``None`` (``kind="goal_only"``); goal vectors all of one dimension.
    kind : {"kinesthetic", "goal_only"}
    teacher, skill : str or None
    object_pose : array, shape (7,), or None
        Pose of the object of attention in the robot frame at recording time.
    meta : dict
        Free-form JSON-serialisable metadata.
    """

    keyframes: tuple[Keyframe, ...]
    kind: Kind = "kinesthetic"
    teacher: str | None = None
    skill: str | None = None
    object_pose: np.ndarray | None = None
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        kfs = tuple(self.keyframes)
        object.__setattr__(self, "keyframes", kfs)
        if self.kind not in KINDS:
            raise InvalidChoiceError("kind", self.kind, KINDS)
        if not kfs:
            raise DataError("keyframes: a demonstration needs at least one keyframe, got 0")
        for i, kf in enumerate(kfs):
            if not isinstance(kf, Keyframe):
                raise DataError(f"keyframe {i}: expected a Keyframe, got {type(kf).__name__}")
            if self.kind == "kinesthetic" and kf.action is None:
                raise DataError(f"keyframe {i}: a kinesthetic demonstration needs an action pose "
                                "at every keyframe")
            if self.kind == "goal_only" and kf.action is not None:
                raise DataError(f"keyframe {i}: a goal-only demonstration has no action poses")
            if kf.goal.shape != kfs[0].goal.shape:
                raise DataError(
                    f"keyframe {i}: goal has dimension {kf.goal.size}, keyframe 0 has {kfs[0].goal.size}")
        for name in ("teacher", "skill"):
            value = getattr(self, name)
            if value is not None and not isinstance(value, str):
                object.__setattr__(self, name, str(value))
        if self.object_pose is not None:
            object.__setattr__(self, "object_pose", _one_pose(self.object_pose, "object_pose"))
        meta = dict(self.meta or {})
        try:
            json.dumps(meta)
        except (TypeError, ValueError) as err:
            raise DataError(f"meta: must be JSON-serialisable ({err})") from None
        object.__setattr__(self, "meta", meta)

    @classmethod
    def from_arrays(cls, goals: np.ndarray, actions: np.ndarray | None = None,
                    **kwargs: Any) -> Demonstration:
        """Build from arrays: ``goals`` shape (T, D) and ``actions`` shape (T, 7) or None (goal-only)."""
        goals = np.asarray(goals, dtype=np.float64)
        if goals.ndim != 2:
            raise DataError(f"goals: expected shape (T, D), got {goals.shape}")
        if actions is None:
            kfs = [Keyframe(None, g) for g in goals]
            kwargs.setdefault("kind", "goal_only")
        else:
            actions = np.asarray(actions, dtype=np.float64)
            if actions.ndim != 2 or actions.shape != (len(goals), 7):
                raise DataError(f"actions: expected shape ({len(goals)}, 7) to match goals, "
                                f"got {actions.shape}")
            kfs = [Keyframe(a, g) for a, g in zip(actions, goals)]
            kwargs.setdefault("kind", "kinesthetic")
        return cls(tuple(kfs), **kwargs)

    @property
    def n_keyframes(self) -> int:
        return len(self.keyframes)

    @property
    def goal_dim(self) -> int:
        return int(self.keyframes[0].goal.size)

    def goals(self) -> np.ndarray:
        """Goal keyframes, shape (T, D)."""
        return np.stack([kf.goal for kf in self.keyframes])

    def actions(self) -> np.ndarray:
        """Action keyframes, shape (T, 7); a goal-only demonstration has none (DataError)."""
        if self.kind != "kinesthetic":
            raise DataError("actions: a goal-only demonstration has no action keyframes")
        # Every keyframe of a kinesthetic demonstration has one (__post_init__); the filter types it.
        return np.stack([kf.action for kf in self.keyframes if kf.action is not None])


class DemoSet(Sequence[Demonstration]):
    """A non-empty collection of demonstrations with one goal dimension.

    ``action_sequences()`` gives the action demonstrations D_A (kinesthetic
    only), ``goal_sequences()`` the goal demonstrations D_G: all of them (the
    paper's "All") or, with ``include_goal_only=False``, the kinesthetic ones
    only ("Reduced").
    """

    def __init__(self, demonstrations: Iterable[Demonstration]):
        demos = tuple(demonstrations)
        if not demos:
            raise DataError("DemoSet: empty; expected at least one demonstration")
        for j, d in enumerate(demos):
            if not isinstance(d, Demonstration):
                raise DataError(f"demonstration {j}: expected a Demonstration, got {type(d).__name__}")
            if d.goal_dim != demos[0].goal_dim:
                raise DataError(
                    f"demonstration {j}: goal dimension {d.goal_dim} differs from demonstration 0's "
                    f"{demos[0].goal_dim}")
        self._demos = demos

    def __len__(self) -> int:
        return len(self._demos)

    def __getitem__(self, index):
        if isinstance(index, slice):
            return DemoSet(self._demos[index])
        return self._demos[index]

    def __iter__(self) -> Iterator[Demonstration]:
        return iter(self._demos)

    def __repr__(self) -> str:
        kin = sum(d.kind == "kinesthetic" for d in self._demos)
        return f"DemoSet({len(self)} demonstrations: {kin} kinesthetic, {len(self) - kin} goal-only)"

    @property
    def goal_dim(self) -> int:
        return self._demos[0].goal_dim

    @property
    def teachers(self) -> list[str]:
        return sorted({d.teacher for d in self._demos if d.teacher is not None})

    @property
    def skills(self) -> list[str]:
        return sorted({d.skill for d in self._demos if d.skill is not None})

    def action_sequences(self) -> list[np.ndarray]:
        """Action keyframes of the kinesthetic demonstrations, a list of arrays (T_k, 7)."""
        return [d.actions() for d in self._demos if d.kind == "kinesthetic"]

    def goal_sequences(self, include_goal_only: bool = True) -> list[np.ndarray]:
        """Goal keyframes, a list of arrays (T_k, D): all demonstrations, or kinesthetic ones only."""
        return [d.goals() for d in self._demos if include_goal_only or d.kind == "kinesthetic"]

    def filter(self, *, teacher: str | None = None, skill: str | None = None, kind: str | None = None,
               exclude_teacher: str | None = None) -> DemoSet:
        """The demonstrations matching every given criterion (DataError if none does)."""
        if kind is not None and kind not in KINDS:
            raise InvalidChoiceError("kind", kind, KINDS)
        keep = [d for d in self._demos
                if (teacher is None or d.teacher == teacher)
                and (exclude_teacher is None or d.teacher != exclude_teacher)
                and (skill is None or d.skill == skill)
                and (kind is None or d.kind == kind)]
        if not keep:
            raise DataError(f"DemoSet.filter: no demonstration with teacher={teacher!r}, skill={skill!r}, "
                            f"kind={kind!r}")
        return DemoSet(keep)

    def save(self, path: str | os.PathLike) -> Path:
        """Write the set to ``path`` (``.npz``) atomically; see the module docstring for the format."""
        arrays: dict[str, np.ndarray] = {}
        entries = []
        for j, d in enumerate(self._demos):
            arrays[f"goal_{j}"] = d.goals()
            if d.kind == "kinesthetic":
                arrays[f"action_{j}"] = d.actions()
            entries.append({
                "kind": d.kind, "teacher": d.teacher, "skill": d.skill, "meta": d.meta,
                "n_keyframes": d.n_keyframes,
                "object_pose": None if d.object_pose is None else [float(v) for v in d.object_pose],
            })
        return write_container(path, DEMOSET_FORMAT, DEMOSET_VERSION,
                               {"goal_dim": self.goal_dim, "demonstrations": entries}, arrays)

    @classmethod
    def load(cls, path: str | os.PathLike) -> DemoSet:
        """Read a set written by :meth:`save`; every field is validated (FormatError names file and field)."""
        manifest, arrays = read_container(path, DEMOSET_FORMAT, DEMOSET_VERSION)
        entries = manifest.get("demonstrations")
        if not isinstance(entries, list) or not entries:
            raise FormatError(f"{path}: field 'demonstrations': expected a non-empty list")
        demos = []
        for j, e in enumerate(entries):
            where = f"{path}: demonstration {j}"
            if not isinstance(e, dict):
                raise FormatError(f"{where}: expected an object, got {type(e).__name__}")
            goal = arrays.get(f"goal_{j}")
            if goal is None:
                raise FormatError(f"{where}: field 'goal_{j}' missing")
            action = arrays.get(f"action_{j}")
            kind = e.get("kind")
            if kind == "kinesthetic" and action is None:
                raise FormatError(f"{where}: field 'action_{j}' missing for a kinesthetic demonstration")
            if goal.ndim != 2 or goal.shape[0] != e.get("n_keyframes"):
                raise FormatError(f"{where}: field 'goal_{j}': shape {goal.shape} does not match "
                                  f"n_keyframes={e.get('n_keyframes')!r}")
            try:
                demos.append(Demonstration.from_arrays(
                    goal, action if kind == "kinesthetic" else None, kind=kind,
                    teacher=e.get("teacher"), skill=e.get("skill"),
                    object_pose=e.get("object_pose"), meta=e.get("meta") or {}))
            except DataError as err:
                raise FormatError(f"{where}: {err}") from None
        try:
            return cls(demos)
        except DataError as err:
            raise FormatError(f"{path}: {err}") from None
