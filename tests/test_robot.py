"""keylfd.robot: simulator-free interfaces and value types."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from keylfd.perception.cloud import PointCloud
from keylfd.robot import STOP, Camera, Capture, Robot, StopExecution, TrackingReport


def test_robot_module_imports_no_simulator():
    code = (
        "import sys, keylfd.robot\n"
        "bad = [m for m in ('mujoco', 'mink', 'keylfd.sim', 'keylfd.execution.action') if m in sys.modules]\n"
        "print(','.join(bad))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


class _ToyArm:
    """A kinematic point 'robot' that satisfies the protocol without any simulator."""

    def __init__(self):
        self.pose = np.array([0.3, 0, 0.5, 1, 0, 0, 0.0])

    def ee_pose(self):
        return self.pose.copy()

    def follow(self, trajectory, on_keyframe=None, execute_unreachable=False):
        return TrackingReport(0.0, 0.0, True)

    def move_to(self, pose, speed=0.2):
        self.pose = np.asarray(pose, float)
        return TrackingReport(0.0, 0.0, True)

    def set_compliant(self, compliant):
        pass

    def guide(self, pose):
        return self.move_to(pose)

    def open_hand(self):
        pass

    def close_hand(self):
        pass


def test_protocols_are_structural():
    assert isinstance(_ToyArm(), Robot)
    assert not isinstance(object(), Robot)

    class _Cam:
        def capture(self):
            raise NotImplementedError

    assert isinstance(_Cam(), Camera)
    assert not isinstance(_ToyArm(), Camera)


def test_values_are_frozen_and_stop_is_a_singleton():
    rep = TrackingReport(0.001, 0.01, False, unreachable=(3, 4))
    with pytest.raises(dataclasses.FrozenInstanceError):
        rep.reachable = True  # type: ignore[misc]
    assert rep.unreachable == (3, 4) and rep.observations == () and not rep.stopped_early
    assert type(STOP)() is STOP and repr(STOP) == "STOP"
    assert issubclass(StopExecution, Exception)
    cloud = PointCloud(np.zeros((2, 2, 3)), np.zeros((2, 2, 3), np.uint8))
    cap = Capture(cloud, cloud.rgb, np.ones((2, 2)), np.eye(3), np.eye(4))
    with pytest.raises(dataclasses.FrozenInstanceError):
        cap.rgb = None  # type: ignore[misc]
