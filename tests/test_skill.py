import json

import numpy as np
import pytest

from keylfd.execution import action
from keylfd.execution import poses
from keylfd.execution.planning import PLANNERS
from keylfd.data.demonstration import DemoSet
from keylfd.errors import DataError, FormatError, InvalidChoiceError
from keylfd.skill import Skill
from keylfd.data.synthetic import ACTION_STEPS, synthetic_demoset, synthetic_observations


@pytest.fixture(scope="module")
def skill():
    return Skill.learn(synthetic_demoset(), restarts=3, random_state=0)


def test_learns_two_models_with_own_sizes(skill):
    assert skill.action_model.n_features_ == 7
    assert skill.goal_model.n_features_ == 43
    assert skill.info["n_action_demonstrations"] == 6 and skill.info["n_goal_demonstrations"] == 9
    assert skill.action_bic and skill.goal_bic
    shortest = min(d.n_keyframes for d in synthetic_demoset() if d.kind == "kinesthetic")
    assert skill.action_bic[0].n_states == shortest


def test_monitoring_tells_success_from_failure(skill):
    for seed in range(3):
        assert skill.monitor(synthetic_observations(True, seed=seed)).success
        assert not skill.monitor(synthetic_observations(False, seed=seed)).success


def test_plan_reaches_the_canonical_steps(skill):
    traj = skill.plan()  # object frame
    kf = traj.keyframe_poses()
    # The plan starts near the first canonical step and ends near the last one.
    assert np.linalg.norm(kf[0, :3] - ACTION_STEPS[0, :3]) < 0.03
    assert np.linalg.norm(kf[-1, :3] - ACTION_STEPS[-1, :3]) < 0.03
    obj = np.array([0.55, 0.1, 0.07, np.cos(0.4), 0, 0, np.sin(0.4)])
    placed = skill.plan(obj)
    d, a = poses.pose_error(placed.keyframe_poses(), poses.object_to_robot(obj, kf))
    assert np.all(d < 1e-9) and np.all(a < 1e-6)


def test_reduced_goal_model_uses_kinesthetic_only():
    s = Skill.learn(synthetic_demoset(), goal_from="kinesthetic", restarts=2, random_state=1)
    assert s.info["n_goal_demonstrations"] == 6


def test_same_seed_same_skill():
    a = Skill.learn(synthetic_demoset(), restarts=2, random_state=5)
    b = Skill.learn(synthetic_demoset(), restarts=2, random_state=5)
    np.testing.assert_array_equal(a.goal_model.means_, b.goal_model.means_)
    np.testing.assert_array_equal(a.action_model.transmat_, b.action_model.transmat_)


def test_bad_learning_input():
    demos = synthetic_demoset()
    with pytest.raises(DataError, match="at least 2 kinesthetic"):
        Skill.learn(DemoSet([demos[0]]), restarts=1)
    with pytest.raises(InvalidChoiceError, match="'all', 'kinesthetic'"):
        Skill.learn(demos, goal_from="some")
    with pytest.raises(DataError, match="DemoSet"):
        Skill.learn([demos[0], demos[1]])


def test_save_load_exact_round_trip(skill, tmp_path):
    path = skill.save(tmp_path / "s.npz")
    back = Skill.load(path)
    q = synthetic_observations(True)
    assert back.monitor(q).log_likelihood == skill.monitor(q).log_likelihood
    np.testing.assert_array_equal(back.plan().poses(), skill.plan().poses())
    for a, b in ((skill.action_model, back.action_model), (skill.goal_model, back.goal_model)):
        for name in ("startprob_", "transmat_", "endprob_", "means_", "covars_"):
            np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
    assert back.action_bic == skill.action_bic and back.info == skill.info


def test_load_rejects_damaged_files(skill, tmp_path):
    path = skill.save(tmp_path / "s.npz")
    raw = path.read_bytes()
    (tmp_path / "t.npz").write_bytes(raw[:-100])
    with pytest.raises(FormatError, match="t.npz"):
        Skill.load(tmp_path / "t.npz")
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    manifest = json.loads(str(arrays["manifest"]))
    manifest["version"] = 0
    np.savez(tmp_path / "old.npz", **{**arrays, "manifest": np.array(json.dumps(manifest))})
    with pytest.raises(FormatError, match="version 0"):
        Skill.load(tmp_path / "old.npz")
    key = next(k for k in arrays if k.startswith("goal__"))
    np.savez(tmp_path / "edit.npz", **{**arrays, key: arrays[key] * 1.01})
    with pytest.raises(FormatError, match="edited"):
        Skill.load(tmp_path / "edit.npz")
    demo_file = synthetic_demoset().save(tmp_path / "demos.npz")
    with pytest.raises(FormatError, match="keylfd.demoset.*expected 'keylfd.skill'"):
        Skill.load(demo_file)


def test_degenerate_but_valid_data_learns():
    rng = np.random.default_rng(0)
    from keylfd.data.demonstration import Demonstration

    pose = np.array([0.1, 0, 0.2, 1.0, 0, 0, 0])
    demos = DemoSet([Demonstration.from_arrays(np.ones((1, 43)) + rng.normal(0, 1e-3, (1, 43)) * (k % 2),
                                               pose[None, :]) for k in range(3)])
    s = Skill.learn(demos, restarts=2, random_state=0)
    v = s.monitor(np.ones((1, 43)))
    assert np.isfinite(v.log_likelihood)
    assert s.plan().n_samples >= 1


def test_every_planner_plans_and_names_are_validated(skill):
    from keylfd.execution.planning import KEYFRAMES

    n_demo = sorted(d.n_keyframes for d in synthetic_demoset() if d.kind == "kinesthetic")
    lengths = [d.n_keyframes for d in synthetic_demoset() if d.kind == "kinesthetic"]
    assert skill.info["action_lengths"] == lengths
    assert len(skill.info["action_paths"]) == len(n_demo)
    for name in PLANNERS:
        traj = skill.plan(planner=name)
        n_states = len(skill.state_path(planner=name))
        if KEYFRAMES[name] in ("clusters", "split_means"):  # a split state is gone through as two keyframes
            assert len(traj.keyframe_index) >= n_states
        else:
            assert len(traj.keyframe_index) == n_states
    assert skill.state_path(planner="alg1") == action.state_path(skill.action_model)
    expected = ("planner: got 'fastest', expected one of 'alg1', 'viterbi', 'coverage', 'medoid', 'split', "
                "'demo', 'demo_means'")
    with pytest.raises(InvalidChoiceError, match=expected):
        skill.plan(planner="fastest")


def test_a_skill_saved_without_the_demonstrations_structure_still_plans(skill, tmp_path):
    import dataclasses

    dropped = ("action_lengths", "action_paths", "action_keyframes")
    old = dataclasses.replace(skill, info={k: v for k, v in skill.info.items() if k not in dropped})
    back = Skill.load(old.save(tmp_path / "old.npz"))
    for name in PLANNERS:
        assert len(back.plan(planner=name).keyframe_index) >= 2


def test_goal_ridge_is_chosen_from_the_goal_demonstrations_and_saved(skill, tmp_path):
    from keylfd.ridge import choose_ridge

    demos = synthetic_demoset()
    chosen = choose_ridge(demos.goal_sequences(include_goal_only=True))
    assert skill.goal_model.reg_covar == chosen.ridge
    assert skill.info["goal_ridge"]["ridge"] == chosen.ridge and skill.info["goal_ridge"]["setting"] == "auto"
    assert skill.action_model.reg_covar == 1e-3  # the action model keeps its own ridge
    back = Skill.load(skill.save(tmp_path / "s.npz"))
    assert back.goal_model.reg_covar == chosen.ridge and back.info["goal_ridge"] == skill.info["goal_ridge"]
    fixed = Skill.learn(demos, restarts=1, random_state=0, goal_ridge=0.05)
    assert fixed.goal_model.reg_covar == 0.05 and fixed.info["goal_ridge"]["setting"] == 0.05
    with pytest.raises(DataError, match="goal ridge"):
        Skill.learn(demos, restarts=1, goal_ridge="big")


def test_skill_saved_before_the_ridge_choice_still_loads(tmp_path):
    old = Skill.learn(synthetic_demoset(), restarts=1, random_state=0, goal_ridge=1e-3)
    path = old.save(tmp_path / "s.npz")
    with np.load(path, allow_pickle=False) as npz:
        arrays = {k: npz[k] for k in npz.files}
    manifest = json.loads(str(arrays["manifest"]))
    del manifest["info"]["goal_ridge"]  # what an older keylfd wrote
    np.savez(tmp_path / "old.npz", **{**arrays, "manifest": np.array(json.dumps(manifest))})
    back = Skill.load(tmp_path / "old.npz")
    assert back.goal_model.reg_covar == 1e-3 and "goal_ridge" not in back.info


def test_config_is_what_learn_was_given_and_survives_save_load(tmp_path):
    demos = synthetic_demoset()
    s = Skill.learn(demos, goal_from="kinesthetic", restarts=2, random_state=3, goal_ridge=0.1, n_iter=40)
    c = s.config
    assert (c.goal_from, c.restarts, c.random_state, c.goal_ridge, c.hmm_kwargs) == \
        ("kinesthetic", 2, 3, 0.1, {"n_iter": 40})
    assert Skill.load(s.save(tmp_path / "s.npz")).config == c
    with pytest.raises(InvalidChoiceError, match="hmm_kwargs"):
        Skill.learn(demos, restarts=1, n_states=3)


def test_progress_and_precondition_are_fitted_with_the_skills_settings_and_saved(skill, tmp_path):
    from keylfd.monitoring.precondition import PreconditionCheck
    from keylfd.monitoring.progress import fit_progress_threshold

    demos = synthetic_demoset()
    fitted = skill.fit_progress(demos).fit_precondition(demos)
    c = skill.config
    # The same as calling the fits by hand with the skill's own settings (independent path).
    expected = fit_progress_threshold(demos.goal_sequences(), restarts=c.restarts,
                                      random_state=c.random_state or 0, covariance=c.covariance,
                                      reg_covar=skill.goal_model.reg_covar)
    assert fitted.progress == expected
    check = PreconditionCheck.fit(demos, restarts=c.restarts, random_state=c.random_state or 0,
                                  covariance=c.covariance, reg_covar=skill.goal_model.reg_covar)
    assert fitted.precondition.threshold == check.threshold
    back = Skill.load(fitted.save(tmp_path / "fitted.npz"))
    assert back.progress == fitted.progress
    assert back.precondition.threshold == fitted.precondition.threshold
    assert back.precondition.scores == fitted.precondition.scores
    q = demos[0].goals()[0]
    assert back.precondition.check(back.goal_model, q) == fitted.precondition.check(fitted.goal_model, q)
    assert skill.progress is None  # fit_* return copies


@pytest.mark.parametrize("field, value", [("progress", {"thresholds": ["x"]}), ("progress", [1, 2]),
                                          ("precondition", {"scores": []}), ("config", {"restarts": 0})])
def test_load_rejects_a_damaged_progress_precondition_or_config(skill, tmp_path, field, value):
    from keylfd.data.container import read_container, write_container
    from keylfd.skill import SKILL_FORMAT, SKILL_VERSION

    path = skill.save(tmp_path / "s.npz")
    manifest, arrays = read_container(path, SKILL_FORMAT, SKILL_VERSION)
    manifest[field] = value
    write_container(path, SKILL_FORMAT, SKILL_VERSION, manifest, arrays)
    with pytest.raises(FormatError, match=f"s.npz: {field}"):
        Skill.load(path)
