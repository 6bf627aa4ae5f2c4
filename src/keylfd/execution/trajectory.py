"""End-effector trajectories: quintic splines through keyframe poses, and their CSV files.

A trajectory joins keyframe poses by segments with zero velocity and
acceleration at every keyframe (quintic Hermite segments,
:meth:`scipy.interpolate.BPoly.from_derivatives`); orientation follows the same
quintic time scaling along the shortest arc (:class:`scipy.spatial.transform.Slerp`).
Segments are straight lines in position, as the paper's Sec. 4.6 says.

CSV format (``Trajectory.write_csv``)::

    # frame: robot            (or "# frame: object")
    # keyframes: 0 41 97      (sample index of every keyframe; optional on reading)
    t,x,y,z,qw,qx,qy,qz
    0.000,0.5,0.0,0.2,1.0,0.0,0.0,0.0
    ...
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from keylfd.data.container import atomic_write
from keylfd.execution import poses
from keylfd.errors import DataError, FormatError, InvalidChoiceError
from keylfd.execution.limits import ARM_LIMITS

FRAMES = ("robot", "object")
CSV_HEADER = "t,x,y,z,qw,qx,qy,qz"

#: Sample budget of one trajectory: :func:`spline` refuses to plan more samples and
#: :class:`Trajectory` refuses to hold more (about 11 MB of arrays, a 20 MB CSV).
MAX_SAMPLES = 200_000
#: Longest trajectory in seconds: what a robot tracking at 100 Hz turns into MAX_SAMPLES set-points.
MAX_DURATION = MAX_SAMPLES * 0.01
#: Largest trajectory CSV read (bytes): MAX_SAMPLES rows of eight numbers with room to spare.
MAX_CSV_BYTES = MAX_SAMPLES * 160


class SampleBudgetError(DataError):
    """A trajectory over the sample budget (:data:`MAX_SAMPLES`) or duration budget (:data:`MAX_DURATION`).

    Attributes
    ----------
    parameter : str or None
        The :func:`spline` parameter to raise ("v_avg", "angular_speed"), besides ``dt``;
        None when the trajectory was given, not planned.
    detail : str
        The message without the advice of what to change.
    """

    def __init__(self, detail: str, parameter: str | None = None):
        super().__init__(detail if parameter is None else f"{detail}; raise {parameter} or dt")
        self.parameter = parameter
        self.detail = detail


@dataclass(frozen=True, eq=False)
class Trajectory:
    """A sampled end-effector trajectory.

    Attributes
    ----------
    times : array, shape (S,)
        Sample times in seconds, starting at 0, spaced by ``dt``.
    positions : array, shape (S, 3)
    quaternions : array, shape (S, 4)
        Unit quaternions, w first, with continuous signs.
    keyframe_index : array of int, shape (K,)
        Sample index of every keyframe (where monitoring observes).
    frame : {"robot", "object"}
        Frame the poses are expressed in.
    """

    times: np.ndarray
    positions: np.ndarray
    quaternions: np.ndarray
    keyframe_index: np.ndarray
    frame: str = "robot"

    def __post_init__(self) -> None:
        t = np.asarray(self.times, dtype=np.float64)
        p = np.asarray(self.positions, dtype=np.float64)
        q = np.asarray(self.quaternions, dtype=np.float64)
        k = np.asarray(self.keyframe_index, dtype=np.int64)
        if t.ndim != 1 or t.size == 0:
            raise DataError(f"Trajectory.times: expected shape (S,) with S > 0, got {t.shape}")
        if t.size > MAX_SAMPLES:
            raise SampleBudgetError(f"Trajectory: {t.size} samples, over the budget of {MAX_SAMPLES}")
        if p.shape != (t.size, 3) or q.shape != (t.size, 4):
            raise DataError(f"Trajectory: positions {p.shape} / quaternions {q.shape} "
                            f"do not match {t.size} times")
        if not (np.isfinite(t).all() and np.isfinite(p).all() and np.isfinite(q).all()):
            raise DataError("Trajectory: contains NaN or infinite values")
        if np.any(np.diff(t) <= 0):
            raise DataError("Trajectory.times: must be strictly increasing")
        if t[-1] - t[0] > MAX_DURATION:
            raise SampleBudgetError(f"Trajectory: lasts {t[-1] - t[0]:.6g} s, "
                                    f"over the budget of {MAX_DURATION:g} s")
        if k.ndim != 1 or np.any(k < 0) or np.any(k >= t.size) or np.any(np.diff(k) < 0):
            raise DataError("Trajectory.keyframe_index: expected non-decreasing sample indices "
                            f"in [0, {t.size})")
        if self.frame not in FRAMES:
            raise InvalidChoiceError("Trajectory.frame", self.frame, FRAMES)
        q = poses.check_pose(np.hstack([p, q]), "Trajectory.quaternions")[:, 3:]
        for name, a in (("times", t), ("positions", p), ("quaternions", q), ("keyframe_index", k)):
            a.setflags(write=False)
            object.__setattr__(self, name, a)

    @property
    def n_samples(self) -> int:
        return int(self.times.size)

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])

    def poses(self) -> np.ndarray:
        """All samples as poses, shape (S, 7)."""
        return np.hstack([self.positions, self.quaternions])

    def keyframe_poses(self) -> np.ndarray:
        """The keyframe samples as poses, shape (K, 7)."""
        return self.poses()[self.keyframe_index]

    def in_robot_frame(self, object_pose: np.ndarray) -> Trajectory:
        """An object-frame trajectory placed by ``object_pose`` (shape (7,), object in robot frame)."""
        if self.frame == "robot":
            return self
        placed = poses.object_to_robot(object_pose, self.poses())
        q = poses.align_quaternion_signs(placed[:, 3:])
        return Trajectory(self.times, placed[:, :3], q, self.keyframe_index, "robot")

    def to_csv(self) -> str:
        """The CSV text described in the module docstring."""
        keyframes = " ".join(str(int(i)) for i in self.keyframe_index)
        lines = [f"# frame: {self.frame}", "# keyframes: " + keyframes, CSV_HEADER]
        data = np.column_stack([self.times, self.positions, self.quaternions])
        lines += [",".join(f"{v:.9g}" for v in row) for row in data]
        return "\n".join(lines) + "\n"

    def write_csv(self, path: str | os.PathLike) -> Path:
        """Write :meth:`to_csv` to ``path``, atomically."""
        text = self.to_csv().encode()
        return atomic_write(path, lambda fh: fh.write(text))

    @classmethod
    def read_csv(cls, path: str | os.PathLike) -> Trajectory:
        """Read a trajectory CSV.

        Without a ``# keyframes`` line the first and last samples are the keyframes.
        """
        path = Path(path)
        try:
            size = path.stat().st_size
            if size > MAX_CSV_BYTES:
                raise FormatError(f"{path}: {size} bytes, larger than a trajectory of at most {MAX_SAMPLES} "
                                  f"samples can be ({MAX_CSV_BYTES} bytes)")
            text = path.read_text(encoding="utf-8").splitlines()
        except OSError as err:
            raise FormatError(f"{path}: cannot read trajectory: {err.strerror}") from None
        except UnicodeDecodeError:
            raise FormatError(f"{path}: not a trajectory CSV (not UTF-8 text)") from None
        if not text or not text[0].startswith("# frame:"):
            raise FormatError(f"{path}: line 1: expected '# frame: robot' or '# frame: object'")
        frame = text[0].split(":", 1)[1].strip()
        if frame not in FRAMES:
            raise FormatError(f"{path}: line 1: frame {frame!r}, expected one of {', '.join(FRAMES)}")
        keyframes = None
        row = 1
        while row < len(text) and text[row].startswith("#"):
            if text[row].startswith("# keyframes:"):
                try:
                    keyframes = [int(v) for v in text[row].split(":", 1)[1].split()]
                except ValueError:
                    raise FormatError(f"{path}: line {row + 1}: keyframe indices must be integers") from None
            row += 1
        if row >= len(text) or text[row].strip().replace(" ", "") != CSV_HEADER:
            raise FormatError(f"{path}: line {row + 1}: expected the header '{CSV_HEADER}'")
        values = []
        for n, line in enumerate(text[row + 1:], start=row + 2):
            if not line.strip():
                continue
            cells = line.split(",")
            try:
                parsed = [float(c) for c in cells]
            except ValueError:
                raise FormatError(f"{path}: line {n}: expected 8 numbers, got {line!r}") from None
            if len(parsed) != 8:
                raise FormatError(f"{path}: line {n}: expected 8 columns ({CSV_HEADER}), got {len(parsed)}")
            values.append(parsed)
        if not values:
            raise FormatError(f"{path}: no samples after the header")
        data = np.array(values)
        if keyframes is None:
            keyframes = sorted({0, len(data) - 1})
        try:
            return cls(data[:, 0] - data[0, 0], data[:, 1:4], data[:, 4:8], np.array(keyframes), frame)
        except DataError as err:
            raise FormatError(f"{path}: {err}") from None


#: Peak acceleration of the quintic rest-to-rest time scaling: this times distance / duration^2.
QUINTIC_PEAK_ACCELERATION = 10.0 / math.sqrt(3.0)
#: Segments are planned at most at this fraction of the arm's accelerations: the rest covers the
#: finite differences of the samples that a driver checks (:func:`keylfd.execution.limits.check_motion`).
ACCELERATION_MARGIN = 0.5


def spline(keyframes: np.ndarray, v_avg: float = 0.1, dt: float = 0.01, angular_speed: float = 0.5,
           frame: str = "robot", limits=ARM_LIMITS) -> Trajectory:
    """Quintic spline through keyframe poses at an average speed.

    Parameters
    ----------
    keyframes : array, shape (K, 7)
        Poses x, y, z, qw, qx, qy, qz to pass through, in order.
    v_avg : float
        Average translational speed in m/s: a segment lasts distance / v_avg ...
    dt : float
        Sampling period in s.  Segment durations are rounded up to a whole
        number of samples so that every keyframe is a sample.
    angular_speed : float
        ... or, if longer, rotation angle / angular_speed (rad/s), so a nearly
        pure rotation still gets time; and never so short that the segment's
        peak acceleration (linear or angular) exceeds ``ACCELERATION_MARGIN``
        of ``limits``' (a short step between two close keyframes).
    frame : {"robot", "object"}
    limits : keylfd.execution.limits.MotionLimits
        The arm whose accelerations bound the segments' durations.

    Returns
    -------
    Trajectory
        Zero velocity and acceleration at every keyframe.

    Raises
    ------
    SampleBudgetError
        The trajectory would have more than :data:`MAX_SAMPLES` samples; the
        count is computed from the segment durations before any array of that
        size is made, and the error names the parameter to raise.
    """
    for name, value in (("v_avg", v_avg), ("dt", dt), ("angular_speed", angular_speed)):
        if not (math.isfinite(value) and value > 0):
            raise DataError(f"spline: {name} must be a positive number, got {value}")
    kf = poses.check_pose(np.atleast_2d(keyframes), "spline: keyframes")
    if kf.ndim != 2 or len(kf) == 0:
        raise DataError(f"spline: keyframes: expected shape (K, 7) with K > 0, got {kf.shape}")
    q = poses.align_quaternion_signs(kf[:, 3:])
    if len(kf) == 1:
        return Trajectory(np.zeros(1), kf[:, :3], q, np.zeros(1, dtype=int), frame)
    dist, ang = poses.pose_error(kf[:-1], kf[1:])
    fast = ACCELERATION_MARGIN / QUINTIC_PEAK_ACCELERATION
    seconds = np.maximum.reduce([dist / v_avg, ang / angular_speed,
                                 np.sqrt(dist / (fast * limits.max_acceleration)),
                                 np.sqrt(ang / (fast * limits.max_angular_acceleration))])
    steps_f = np.maximum(np.ceil(seconds / dt - 1e-9), 1.0)
    n_samples = float(np.sum(steps_f)) + 1.0  # computed before anything of that size is allocated
    if not n_samples <= MAX_SAMPLES:
        rotation_bound = float(np.sum(seconds[ang / angular_speed > dist / v_avg]))
        parameter = "angular_speed" if rotation_bound > 0.5 * float(np.sum(seconds)) else "v_avg"
        raise SampleBudgetError(
            f"spline: {n_samples:.4g} samples ({float(np.sum(seconds)):.4g} s at dt = {dt:g} s), "
            f"over the budget of {MAX_SAMPLES} samples", parameter)
    steps = steps_f.astype(np.int64)
    index = np.concatenate([[0], np.cumsum(steps)])
    knots = index * dt
    zeros3 = np.zeros(3)
    from scipy.interpolate import BPoly  # here: importing scipy costs a learn-only process ~0.5 s
    from scipy.spatial.transform import Rotation, Slerp

    position = BPoly.from_derivatives(knots, [[p, zeros3, zeros3] for p in kf[:, :3]])
    # The same quintic time scaling, as a knot counter u(t) in [i, i+1] on segment i.
    progress = BPoly.from_derivatives(knots, [[float(i), 0.0, 0.0] for i in range(len(kf))])
    slerp = Slerp(np.arange(len(kf), dtype=np.float64), Rotation.from_quat(q, scalar_first=True))
    times = np.arange(index[-1] + 1) * dt
    u = np.clip(progress(times), 0.0, len(kf) - 1.0)
    quats = poses.align_quaternion_signs(slerp(u).as_quat(scalar_first=True))
    positions = position(times)
    positions[index] = kf[:, :3]
    quats[index] = _match_signs(q, quats[index])
    return Trajectory(times, positions, quats, index, frame)


def _match_signs(exact: np.ndarray, sampled: np.ndarray) -> np.ndarray:
    """Exact keyframe quaternions with the sampled sequence's signs (keeps signs continuous)."""
    flip = np.sum(exact * sampled, axis=1) < 0
    out = exact.copy()
    out[flip] = -out[flip]
    return out
