"""A deterministic synthetic demonstration set, for ``keylfd demo`` and for tests.

It imitates the close-the-box skill without a simulator: the action keyframes
are noisy end-effector poses around four canonical steps in the box frame
(approach behind the open lid, under the lid, push it over, above the box),
marked 4-6 times per demonstration; the goal keyframes are 43-D vectors that
follow the lid angle through a fixed smooth map plus sensor-like noise, with
some dimensions constant (as real features often are).  A failed execution is
the paper's common close-the-box failure: the fingers catch the box body and
tilt it, and the lid falls back open.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from keylfd.data.demonstration import Demonstration, DemoSet

#: Canonical action steps in the box frame: position (m) and rotation (rotvec, rad).
ACTION_STEPS = np.array([
    [-0.24, 0.00, 0.30, 0.0, 2.2, 0.0],   # behind the open lid
    [-0.15, 0.05, 0.12, 0.3, 1.7, 0.0],   # fingers under the lid
    [0.00, -0.05, 0.34, 0.0, 2.6, 0.3],   # lid pushed past vertical
    [0.10, 0.00, 0.20, 0.0, 3.1, 0.0],    # above the closed box
])
#: Lid angle (rad, 0 = closed) the camera sees at each step.
LID_AT_STEP = np.array([1.9, 1.85, 1.2, 0.0])
GOAL_DIM = 43


def _goal_map(rng: np.random.Generator):
    w = rng.normal(size=(4, GOAL_DIM))
    constant = rng.choice(GOAL_DIM, size=4, replace=False)
    offset = rng.normal(size=GOAL_DIM) * 5

    def features(lid: np.ndarray, tilt: np.ndarray | float = 0.0) -> np.ndarray:
        tilt = np.broadcast_to(tilt, np.shape(lid))
        basis = np.stack([np.cos(lid), np.sin(lid), lid, tilt], axis=-1)
        f = basis @ w * 3 + offset
        f[..., constant] = offset[constant]
        return f

    return features, constant


def synthetic_demoset(n_kinesthetic: int = 6, n_goal_only: int = 3, seed: int = 0) -> DemoSet:
    """Demonstrations of a synthetic close-the-box skill (4-6 keyframes each)."""
    rng = np.random.default_rng(seed)
    features, constant = _goal_map(np.random.default_rng(1234))
    demos = []
    for j in range(n_kinesthetic + n_goal_only):
        kind = "kinesthetic" if j < n_kinesthetic else "goal_only"
        steps = _marked_steps(rng)
        goals = observe(features, constant, LID_AT_STEP[steps] + rng.normal(0, 0.05, len(steps)), rng)
        actions = None
        if kind == "kinesthetic":
            pos = ACTION_STEPS[steps, :3] + rng.normal(0, 0.005, (len(steps), 3))
            rot = Rotation.from_rotvec(ACTION_STEPS[steps, 3:] + rng.normal(0, 0.02, (len(steps), 3)))
            actions = np.hstack([pos, rot.as_quat(scalar_first=True)])
        demos.append(Demonstration.from_arrays(goals, actions, kind=kind, teacher=f"synthetic-{j % 3}",
                                               skill="close_box", meta={"steps": steps.tolist()}))
    return DemoSet(demos)


def _marked_steps(rng: np.random.Generator) -> np.ndarray:
    """Which canonical steps a teacher marks: each of the four, some twice (4-6 keyframes)."""
    steps = [0, 1, 2, 3]
    for _ in range(rng.integers(0, 3)):
        k = int(rng.integers(0, len(steps)))
        steps.insert(k, steps[k])
    return np.array(steps[:6])


def observe(features, constant, lid: np.ndarray, rng: np.random.Generator,
            tilt: np.ndarray | float = 0.0) -> np.ndarray:
    f = features(np.asarray(lid), tilt)
    noise = rng.normal(0, 0.15, f.shape)
    noise[:, constant] = 0.0
    return f + noise


def synthetic_observations(success: bool, seed: int = 0) -> np.ndarray:
    """Goal observations at the keyframes of one execution, shape (4, 43).

    Success: the lid closes.  Failure: the box is tilted (0.3 rad) from the second
    keyframe on and the lid falls back open.
    """
    rng = np.random.default_rng(seed + 10_000)
    features, constant = _goal_map(np.random.default_rng(1234))
    lid = LID_AT_STEP.copy() if success else np.array([1.9, 1.85, 1.5, 1.9])
    tilt = 0.0 if success else np.array([0.0, 0.3, 0.3, 0.3])
    return observe(features, constant, lid + rng.normal(0, 0.05, 4), rng, tilt)
