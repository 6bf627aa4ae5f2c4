"""Files and module names of keylfd 0.1's flat layout keep working after the move to packages.

``tests/data/layout_0_1`` holds a DemoSet and a Skill saved by the 0.1 code (commit 4e183a4),
and what that code computed from them (``expected.npz``: the default plan, a goal score).
"""

import importlib
from pathlib import Path

import numpy as np
import pytest

from keylfd.config import LearnConfig
from keylfd.data.demonstration import DemoSet
from keylfd.skill import Skill

DATA = Path(__file__).parent / "data" / "layout_0_1"


def test_demoset_and_skill_of_the_old_layout_load_and_compute_the_same():
    demos = DemoSet.load(DATA / "demos.npz")
    skill = Skill.load(DATA / "skill.npz")
    expected = np.load(DATA / "expected.npz", allow_pickle=False)
    assert np.array_equal(skill.plan().poses(), expected["plan"])
    assert skill.goal_model.score(demos[0].goals()) == float(expected["goal_score"])
    # The old file had no config: it is read from the provenance the old code recorded.
    assert skill.config == LearnConfig.from_info(skill.info, skill.goal_model.reg_covar)
    assert skill.config.restarts == 2 and skill.config.random_state == 0
    assert skill.progress is None and skill.precondition is None


def test_old_skill_saved_again_keeps_its_config(tmp_path):
    skill = Skill.load(DATA / "skill.npz")
    again = Skill.load(skill.save(tmp_path / "again.npz"))
    assert again.config == skill.config and again.info == skill.info


@pytest.mark.parametrize("old, new, name", [
    ("keylfd.demo", "keylfd.data.demonstration", "DemoSet"),
    ("keylfd.synthetic", "keylfd.data.synthetic", "synthetic_demoset"),
    ("keylfd.bic", "keylfd.hmm.selection", "select_bic"),
    ("keylfd.poses", "keylfd.execution.poses", "check_pose"),
    ("keylfd.trajectory", "keylfd.execution.trajectory", "Trajectory"),
    ("keylfd.limits", "keylfd.execution.limits", "ARM_LIMITS"),
    ("keylfd.action", "keylfd.execution.action", "state_path"),
    ("keylfd.planners", "keylfd.execution.planning", "coverage_path"),
    ("keylfd.monitor", "keylfd.monitoring.monitor", "EarlyMonitor"),
    ("keylfd.precondition", "keylfd.monitoring.precondition", "PreconditionCheck"),
])
def test_old_module_names_are_the_new_modules(old, new, name):
    assert importlib.import_module(old) is importlib.import_module(new)
    assert hasattr(importlib.import_module(old), name)


def test_the_split_early_module_has_both_halves():
    early = importlib.import_module("keylfd.early")
    from keylfd.execution.planning import retry_plans
    from keylfd.monitoring.progress import fit_progress_threshold
    assert early.retry_plans is retry_plans and early.fit_progress_threshold is fit_progress_threshold
    from keylfd.early import Plan, heldout_running  # noqa: F401  (the from-import form works too)
