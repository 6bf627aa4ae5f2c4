"""LearnConfig: validation, its JSON form, and the config of skills saved before it existed."""

import json

import pytest

from keylfd.config import LearnConfig
from keylfd.errors import DataError, FormatError, InvalidChoiceError
from keylfd.ridge import RidgeSearch


def test_defaults_are_skill_learns_defaults():
    c = LearnConfig()
    got = (c.goal_from, c.restarts, c.random_state, c.covariance, c.goal_ridge)
    assert got == ("all", 10, None, "full", "auto")
    assert c.ridge_search == RidgeSearch() and c.hmm_kwargs == {}


@pytest.mark.parametrize("kwargs, error, match", [
    ({"goal_from": "some"}, InvalidChoiceError, "goal_from.*'all', 'kinesthetic'"),
    ({"covariance": "spherical"}, InvalidChoiceError, "covariance.*'full', 'diag'"),
    ({"restarts": 0}, DataError, "restarts"),
    ({"restarts": True}, DataError, "restarts"),
    ({"random_state": -1}, DataError, "random_state"),
    ({"goal_ridge": "big"}, DataError, "goal ridge"),
    ({"goal_ridge": float("nan")}, DataError, "goal ridge"),
    ({"goal_ridge": 0.0}, DataError, "goal ridge"),
    ({"ridge_search": {"grid": [1.0]}}, DataError, "RidgeSearch"),
    ({"hmm_kwargs": {"n_states": 3}}, InvalidChoiceError, "hmm_kwargs.*reg_covar"),
])
def test_bad_settings_raise_one_clear_error(kwargs, error, match):
    with pytest.raises(error, match=match):
        LearnConfig(**kwargs)


def test_json_round_trip():
    c = LearnConfig("kinesthetic", 3, 7, "diag", 0.3, RidgeSearch((0.1, 1.0), 3, 1, 5), {"n_iter": 50})
    text = json.dumps(c.as_dict())
    assert LearnConfig.from_dict(json.loads(text)) == c
    assert LearnConfig.from_dict(json.loads(json.dumps(LearnConfig().as_dict()))) == LearnConfig()


@pytest.mark.parametrize("bad", [[], {"restarts": "many"}, {"ridge_search": 3},
                                 {"ridge_search": {"grid": [0]}}, {"goal_from": 1}])
def test_from_dict_rejects_what_as_dict_never_writes(bad):
    with pytest.raises(FormatError, match="skill.npz: config"):
        LearnConfig.from_dict(bad, where="skill.npz: config")


def test_from_info_reads_what_old_skills_recorded():
    info = {"goal_from": "kinesthetic", "restarts": 4, "covariance": "full", "random_state": 2,
            "teachers": ["T1"]}
    c = LearnConfig.from_info(info, goal_reg_covar=1e-3)
    # a fixed ridge
    assert (c.goal_from, c.restarts, c.random_state, c.goal_ridge) == ("kinesthetic", 4, 2, 1e-3)


def test_from_info_reads_the_ridge_setting_and_search_when_recorded():
    info = {"restarts": 2, "goal_ridge": {"setting": "auto", "ridge": 0.01,
                                          "search": {"grid": [0.01, 1.0], "max_folds": 3, "restarts": 1,
                                                     "random_state": 0, "rule": "..."}}}
    c = LearnConfig.from_info(info, goal_reg_covar=0.01)
    assert c.goal_ridge == "auto" and c.ridge_search == RidgeSearch((0.01, 1.0), 3, 1, 0)
