"""The learned action states drawn over the camera image of each skill's scene (a report figure).

For every evaluation skill: the scene at pose 1 as the camera sees it before an
execution, the object perceived as in a robot trial, and each teacher's
Table-3 action model (same demonstrations, same seed) along its most likely
state path, its state means put in the robot frame at the perceived object pose.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from keylfd.execution import poses
from keylfd.data.demonstration import DemoSet
from keylfd.errors import KeylfdError
from keylfd.skill import Skill
from keylfd.sim.expert import prepare_hand
from keylfd.sim.scenes import make_scene
from keylfd.sim.world import World
from keylfd.study.results import SceneOverlay
from keylfd.study.trials.trial import learn_skill
from keylfd.study.seeds import SKILL_CODES, derived_seed
from keylfd.study.collect.tracking import TrackingPerceiver

#: Scene seed of the overlay images (not one of the trials' scenes).
OVERLAY_SEED = 800


def scene_overlay(skill: str, demoset: DemoSet, teachers: Sequence[str], seed: int, restarts: int,
                  pose: int = 1, models: Mapping[tuple[str, str], Skill | None] | None = None
                  ) -> SceneOverlay | None:
    """The overlay of one skill; None when the object is not found in the image.

    ``models`` are the Table-3 skills already learned, keyed (teacher, skill) (None: learning
    failed); without them each is learned again, with the trials' demonstrations and seed.
    """
    scene_seed = derived_seed(seed, SKILL_CODES[skill], OVERLAY_SEED)
    world = World(make_scene(skill, pose, seed=derived_seed(scene_seed, 1)), seed=derived_seed(scene_seed, 2))
    try:
        prepare_hand(world)
        capture = world.capture()
        perceiver = TrackingPerceiver()
        perceiver.expect_placement(skill, pose)
        try:
            object_pose = perceiver(capture.cloud).box_pose
        except KeylfdError:
            return None
    finally:
        world.close()
    states = {}
    for i, teacher in enumerate(teachers):
        if models is not None:
            model = models.get((teacher, skill))
            if model is None:
                continue  # this teacher's trials learned nothing
        else:
            demos = demoset.filter(teacher=teacher, skill=skill)
            try:
                model = learn_skill(demos, restarts, derived_seed(seed, i, SKILL_CODES[skill], 99))
            except KeylfdError:
                continue  # too few demonstrations left: this teacher's trials learned nothing either
        path = model.state_path()
        means = np.asarray(model.action_model.means_, dtype=np.float64)[list(path.states)]
        keyframes = poses.object_to_robot(object_pose, poses.project_to_se3(means, "action states"))
        states[teacher] = keyframes[:, :3]
    return SceneOverlay(capture.rgb, states, intrinsics=capture.intrinsics,
                        camera_pose=poses.pose_from_matrix(capture.camera_pose),
                        title=f"{skill}: each teacher's most likely action state path at pose {pose}")


def scene_overlays(demoset: DemoSet, teachers: Sequence[str], skills: Sequence[str], seed: int,
                   restarts: int, models: Mapping[tuple[str, str], Skill | None] | None = None
                   ) -> list[SceneOverlay]:
    """One overlay per skill whose object is found (``models``: as for :func:`scene_overlay`)."""
    found = (scene_overlay(s, demoset, teachers, seed, restarts, models=models) for s in skills)
    return [o for o in found if o is not None]
