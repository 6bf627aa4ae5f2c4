"""The object frame perception gives a simulated scene: one frame for every pose (physics ground truth).

Demonstrations taught at different poses are stored in the object frame of their
first keyframe; the action model averages them and the robot executes them in
the frame it perceives.  That only works if perception puts the frame on the
same part of the object at every pose: for the close_box box (square body, lid
standing open behind it) the same rotation at every yaw, for the square pour
bowl the same modulo a quarter turn.
"""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("mujoco")

from scipy.spatial.transform import Rotation

from keylfd.perception import perceive
from keylfd.sim.layout import OBJECT_CENTRE_XY
from keylfd.sim.scenes import make_scene
from keylfd.sim.scenes.placements import JITTER_XY, TablePlacement
from keylfd.sim.world import World

#: Quarter-turn symmetry of the object of attention's shape, per scene (None: no symmetry).
SYMMETRY_DEG = {"close_box": None, "pour": 90.0}


def _yaw_deg(q: np.ndarray) -> float:
    x = Rotation.from_quat(q, scalar_first=True).apply([1.0, 0.0, 0.0])
    return float(np.degrees(np.arctan2(x[1], x[0])))


def _placements(skill: str, n_random: int = 20):
    """The skill's 3 poses (seeded jitter), then ``n_random`` placements at random yaws.

    The random placements are at the centre of the table, jittered as the poses are.
    """
    for pose in (1, 2, 3):
        yield make_scene(skill, pose=pose, seed=pose)
    rng = np.random.default_rng(7)
    for _ in range(n_random):
        scene = make_scene(skill, pose=1, jitter=False)
        xy = OBJECT_CENTRE_XY[:2] + rng.uniform(-JITTER_XY, JITTER_XY, 2)
        scene.nominal = TablePlacement("random", (float(xy[0]), float(xy[1])),
                                       float(rng.uniform(-np.pi, np.pi)))
        yield scene


@pytest.mark.slow
@pytest.mark.parametrize("skill", sorted(SYMMETRY_DEG))
def test_the_perceived_frame_is_the_same_rotation_of_the_true_one_at_every_pose(skill):
    offsets, centre_errors = [], []
    for scene in _placements(skill):
        world = World(scene, seed=0)
        try:
            truth = world.object_pose()
            p = perceive(world.capture().cloud, near=truth[:3])
        finally:
            world.close()
        offsets.append(_yaw_deg(p.box_pose[3:]) - _yaw_deg(truth[3:]))
        centre_errors.append(np.linalg.norm(p.box_pose[:2] - truth[:2]))
    period = SYMMETRY_DEG[skill] or 360.0
    d = (np.asarray(offsets) - offsets[0] + period / 2) % period - period / 2
    assert np.abs(d).max() < 5.0, np.round(offsets, 1)
    if SYMMETRY_DEG[skill] is None:
        assert abs((offsets[0] + 180.0) % 360.0 - 180.0) < 5.0  # and it is the scene's own frame
    assert max(centre_errors) < 0.01
