"""A teacher's demonstrations taught at the three object poses agree in the object frame.

The action model is fitted on end-effector poses relative to the object frame
perceived at each demonstration's first keyframe.  If that frame turned between
poses (a square box's quarter-turn ambiguity) or the teacher's hand ended up
turned half a turn about the tool axis (the cup-holding hand is not symmetric),
the same moment of the skill would land in disjoint places of pose space and the
HMM would give each group its own states.
"""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from scipy.spatial.transform import Rotation  # noqa: E402

from keylfd.study.collect.protocol import collect_teacher  # noqa: E402
from keylfd.study.collect.teachers import teacher  # noqa: E402
from keylfd.teach.store import Store  # noqa: E402


def _tool_yaw_deg(actions: np.ndarray) -> np.ndarray:
    """Direction (deg, object frame) of the tool's x-axis projected on the object's x-y plane."""
    x = Rotation.from_quat(actions[:, 3:], scalar_first=True).apply([1.0, 0.0, 0.0])
    return np.degrees(np.arctan2(x[:, 1], x[:, 0]))


def _spread_deg(angles: np.ndarray) -> float:
    """Largest circular distance of the angles from their circular mean."""
    mean = np.angle(np.mean(np.exp(1j * np.radians(angles))))
    return float(np.abs(np.degrees(np.angle(np.exp(1j * (np.radians(angles) - mean))))).max())


@pytest.mark.slow
def test_kinesthetic_demonstrations_of_all_poses_agree_in_the_object_frame(tmp_path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        collect_teacher(teacher("T2"), 1, tmp_path / "T2.sqlite", ("close_box", "pour"), seed=0,
                        practice=False)
    with Store(tmp_path / "T2.sqlite", recover=False) as store:
        for skill in ("close_box", "pour"):
            demos = [d for d in store.to_demoset(teacher="T2", skill=skill) if d.kind == "kinesthetic"]
            assert len(demos) >= 3, skill  # of 6 (2 at each pose), a few may be dropped as occluded
            # Every demonstration marks its start and its end; both are upright poses of the hand.
            for which in (0, -1):
                yaws = np.array([_tool_yaw_deg(d.actions())[which] for d in demos])
                assert _spread_deg(yaws) < 30.0, (skill, which, np.round(yaws))
