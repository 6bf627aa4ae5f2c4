"""Pre-condition trials: the "done" scene variants (physics ground truth) and the check learned from a
teacher."""

from __future__ import annotations

import json
import os
import warnings

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

from keylfd.sim.expert import SETTLE_SECONDS, prepare_hand, settle  # noqa: E402
from keylfd.sim.scenes import close_box, make_scene, pour  # noqa: E402
from keylfd.sim.world import World  # noqa: E402
from keylfd.study.beyond.precondition_trials import (ALL_RULES, DONE_OPTION, PRIMARY_RULE,  # noqa: E402
                                                   precondition_stats, precondition_trials, scene_plan)
from keylfd.study.report.precondition import markdown  # noqa: E402

pytestmark = pytest.mark.filterwarnings("ignore::RuntimeWarning")


@pytest.mark.parametrize("skill", ["close_box", "pour"])
@pytest.mark.parametrize("pose", [1, 2, 3])
def test_done_scene_satisfies_the_physics_predicate_after_settling(skill, pose):
    world = World(make_scene(skill, pose, seed=pose, **{DONE_OPTION[skill]: True}), seed=4, camera=False)
    prepare_hand(world)
    settle(world, SETTLE_SECONDS[skill])
    out = world.outcome()
    assert out.success, out.reason
    if skill == "close_box":
        assert abs(world.scene.lid_angle_deg(world)) < 1.0
        assert world.scene.box_pose(world)[2] == pytest.approx(close_box.TABLE_TOP_Z, abs=2e-3)
    else:
        assert world.scene.beans_in_bowl(world).all() and not world.scene.beans_in_cup(world).any()
    world.close()
    normal = World(make_scene(skill, pose, seed=pose), seed=4, camera=False)
    prepare_hand(normal)
    settle(normal, SETTLE_SECONDS[skill])
    assert not normal.outcome().success
    normal.close()


@pytest.mark.parametrize("skill", ["close_box", "pour"])
def test_the_option_off_is_the_default_scene(skill):
    a = World(make_scene(skill, 2, seed=9), seed=1, camera=False)
    b = World(make_scene(skill, 2, seed=9, **{DONE_OPTION[skill]: False}), seed=1, camera=False)
    np.testing.assert_array_equal(a.data.qpos, b.data.qpos)
    a.close()
    b.close()


def test_filled_bowl_grid_lies_inside_the_bowl():
    scene = pour.PourScene(1, filled=True, n_beans=64)
    grid = scene.bowl_grid()
    inner = pour.BOWL_SIZE[0] / 2 - pour.BOWL_WALL
    assert grid.shape == (64, 3)
    assert np.all(np.abs(grid[:, :2]) + pour.BEAN_RADIUS < inner)
    gaps = np.linalg.norm(grid[:, None] - grid[None], axis=2) + np.eye(64)
    assert gaps.min() > 2 * pour.BEAN_RADIUS  # no two beans overlap


def _record(teacher: str, skill: str, accepted: list[bool]) -> dict:
    scenes = [{"kind": kind, "pose": pose, "valid": valid, "goal_holds": kind == "done", "found": True,
               "note": "",
               "rules": {r: {"accepted": a} for r in ALL_RULES}}
              for (kind, pose, valid), a in zip(scene_plan(skill), accepted)]
    return {"teacher": teacher, "skill": skill, "checks": {}, "error": None, "scenes": scenes}


def test_stats_count_right_decisions():
    # T1: every decision right; T2: accepts everything (valid 3/3, invalid 0/4).
    recs = [_record("T1", "close_box", [True] * 3 + [False] * 4), _record("T2", "close_box", [True] * 7)]
    stats = precondition_stats(recs)
    a = stats["skills"]["close_box"]["rules"]["start"]
    assert a["valid"] == {"correct": 6, "n": 6, "accuracy": 1.0}
    assert a["invalid"]["correct"] == 4 and a["invalid"]["n"] == 8
    assert a["done"]["n"] == 6 and a["absent"]["n"] == 2
    assert a["overall"]["accuracy"] == pytest.approx(10 / 14)
    assert a["per_teacher"]["T2"]["accuracy"] == pytest.approx(3 / 7)
    text = markdown(stats)
    assert "| close_box | start | 100% (6/6) | 50% (4/8)" in text


def test_check_from_a_collected_teacher_rejects_a_closed_box_and_accepts_the_open_one(tmp_path):
    """One simulated teacher's nine close_box demonstrations (the study's protocol), then the check."""
    from keylfd.study.collect.protocol import collect_teacher
    from keylfd.study.collect.teachers import teacher
    from keylfd.teach.store import Store

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        collect_teacher(teacher("T1"), 0, tmp_path / "T1.sqlite", ("close_box",), seed=7, practice=False)
        with Store(tmp_path / "T1.sqlite", recover=False) as store:
            demos = store.to_demoset(teacher="T1", skill="close_box")
        rec = precondition_trials("T1", 0, "close_box", demos, seed=7, restarts=10)
    assert rec["error"] is None
    by_kind = {}
    for s in rec["scenes"]:
        by_kind.setdefault(s["kind"], []).append(s)
    assert all(s["goal_holds"] for s in by_kind["done"])  # physics: the closed box is already done
    assert not any(s["goal_holds"] for s in by_kind["normal"])
    rule = PRIMARY_RULE
    decisions = {(s["kind"], s["pose"]): s["rules"][rule]["accepted"] for s in rec["scenes"]}
    assert not any(decisions[("done", p)] for p in (1, 2, 3)), rec["scenes"]  # the closed box: rejected
    # The open box: accepted at pose 1 and at least two of the three poses (measured: the 45-degree pose 3,
    # seen brighter and with half the points, is the one this teacher's model sometimes rejects).
    assert decisions[("normal", 1)], rec["scenes"][0]
    assert sum(decisions[("normal", p)] for p in (1, 2, 3)) >= 2, rec["scenes"][:3]
    json.dumps(rec, allow_nan=False)  # results-ready
    json.dumps(precondition_stats([rec]), allow_nan=False)
    absent = by_kind["absent"][0]
    assert not absent["found"] and not any(absent["rules"][r]["accepted"] for r in ALL_RULES)
    # The goal judge's rules were learned on the judge's own features and scored every scene.
    assert rec["judge_features"] and {"judge_start", "judge_start_vs_goal"} <= set(rec["checks"])
    assert rec["checks"]["judge_start_vs_goal"]["ratio_threshold"] is not None
    assert all(s["rules"]["judge_start_vs_goal"]["score"] is not None for s in rec["scenes"] if s["found"])
