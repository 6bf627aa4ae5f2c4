"""The study's phase profile: fits counted in worker processes arrive in the caller, ridge choices travel."""

from __future__ import annotations

import os

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

from keylfd import ridge  # noqa: E402
from keylfd.hmm import select_bic  # noqa: E402
from keylfd.study.parallel import map_tasks  # noqa: E402
from keylfd.study.profile import Profile, markdown, table  # noqa: E402

SEARCH = ridge.RidgeSearch(grid=(0.01, 1.0), max_folds=2, restarts=1, random_state=0)


def _data(seed: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [np.cumsum(rng.normal(size=(4, 3)), axis=0) for _ in range(4)]


def _fit(seed: int) -> int:
    return int(select_bic(_data(100), restarts=2, random_state=seed).model.n_states)


def _ridge(seed: int) -> float:
    return ridge.choose_ridge(_data(seed), SEARCH).ridge


def test_worker_fits_are_counted_in_the_caller_once():
    profile = Profile()
    with profile.phase("two workers"):
        map_tasks(_fit, [0, 0, 1], jobs=2)
    with profile.phase("in process"):
        map_tasks(_fit, [0, 2], jobs=1)
    workers = profile.phases["two workers"]["fits"]
    # the second seed-0 task either repeated the selection or, in the same worker, reused it
    assert workers["select_bic"]["calls"] + workers.get("select_bic_reused", {"calls": 0})["calls"] == 3
    assert workers["select_bic"]["distinct"] == 2
    assert workers["task_cpu"]["seconds"] > 0
    here = profile.phases["in process"]["fits"]
    assert here["select_bic"]["calls"] + here["select_bic_reused"]["calls"] == 2
    assert here["select_bic"].get("already_done", 0) + here["select_bic_reused"]["calls"] >= 1  # seed 0 again
    rows = table(profile.as_dict())
    assert [r[0] for r in rows] == ["two workers", "in process"]
    assert "| two workers |" in markdown(profile.as_dict())


def test_a_ridge_choice_made_in_a_worker_is_reused_by_a_later_task():
    profile = Profile()
    with profile.phase("first"):
        first = map_tasks(_ridge, [7, 8], jobs=2)
    with profile.phase("again"):
        again = map_tasks(_ridge, [7, 8], jobs=2)
    assert again == first
    fits = profile.phases["again"]["fits"]
    assert fits["choose_ridge"]["calls"] == 0 and fits["choose_ridge_reused"]["calls"] == 2
