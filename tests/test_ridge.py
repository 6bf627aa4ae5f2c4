import math

import numpy as np
import pytest

from keylfd.errors import DataError
from keylfd.hmm import select_bic
from keylfd.ridge import DEFAULT_RIDGE, RidgeSearch, choose_ridge, resolve_ridge, with_goal_ridge


def gaussian_sequences(n, dim, length, seed, spread=1.0):
    rng = np.random.default_rng(seed)
    return [rng.normal(scale=spread, size=(length, dim)) for _ in range(n)]


def test_choice_equals_a_brute_force_loop_over_the_grid():
    seqs = gaussian_sequences(5, 6, 3, seed=1)
    search = RidgeSearch(grid=(1e-3, 0.1, 1.0, 10.0), max_folds=3, restarts=1, random_state=4)
    choice = choose_ridge(seqs, search)
    # Independent recomputation: the documented folds (child 0 shuffles, child j + 1 seeds fold j).
    children = np.random.SeedSequence(4).spawn(4)
    order = np.random.default_rng(children[0]).permutation(5)
    folds = np.array_split(order, 3)
    means = []
    for ridge in search.grid:
        held = {}
        for fold, child in zip(folds, children[1:]):
            train = [s for j, s in enumerate(seqs) if j not in fold]
            seed = int(child.generate_state(1)[0])
            model, _ = select_bic(train, restarts=1, random_state=seed, reg_covar=ridge)
            held.update({int(i): model.score(seqs[i]) for i in fold})
        means.append(np.mean([held[i] for i in range(5)]))
    assert choice.mean_scores == pytest.approx(means, rel=1e-12)
    assert choice.ridge == search.grid[int(np.argmax(means))]
    assert choice.n_folds == 3 and not choice.fallback


def test_few_samples_in_many_dimensions_need_a_large_ridge_and_many_samples_a_small_one():
    # 20-D, 3 sequences of 2 keyframes: a state's covariance is all ridge; held out, a tiny one is hopeless.
    few = choose_ridge(gaussian_sequences(4, 20, 2, seed=2))
    assert few.ridge >= 0.3
    # 2-D, strongly correlated features, 40 one-keyframe sequences (BIC starts, and here stays, at one
    # state): the sample covariance is well determined and its correlation is what predicts held-out
    # points; a large ridge washes it out.
    rng = np.random.default_rng(3)
    z = rng.normal(size=(40, 1, 1))
    seqs = [np.concatenate([zk, zk + 0.01 * rng.normal(size=zk.shape)], axis=1) for zk in z]
    many = choose_ridge(seqs, RidgeSearch(restarts=1))
    assert many.ridge <= 1e-2
    assert math.isfinite(max(many.mean_scores))


def test_fallback_fixed_ridge_and_bad_settings():
    assert choose_ridge(gaussian_sequences(2, 3, 3, seed=0)) .fallback
    assert choose_ridge(gaussian_sequences(2, 3, 3, seed=0)).ridge == DEFAULT_RIDGE
    assert resolve_ridge(0.3, []).ridge == 0.3
    assert with_goal_ridge([], {"reg_covar": 0.05, "n_iter": 5}) == {"reg_covar": 0.05, "n_iter": 5}
    for bad in ("big", -1.0, 0.0, math.nan, True):
        with pytest.raises(DataError, match="goal ridge"):
            resolve_ridge(bad, [])
    with pytest.raises(DataError, match="increasing"):
        RidgeSearch(grid=(1.0, 0.1))
    with pytest.raises(DataError, match="reg_covar"):
        choose_ridge(gaussian_sequences(3, 2, 3, seed=0), reg_covar=0.1)


def test_ridge_search_from_dict_inverts_as_dict():
    from keylfd.ridge import RidgeSearch

    search = RidgeSearch((0.01, 1.0), 3, 1, 5)
    assert RidgeSearch.from_dict(search.as_dict()) == search  # the "rule" text is ignored
    with pytest.raises(DataError, match="ridge search"):
        RidgeSearch.from_dict([0.01, 1.0])


def test_a_choice_made_once_is_reused_for_the_same_sequences_and_settings():
    from keylfd import ridge, tally
    from keylfd.tally import remembering

    seqs = gaussian_sequences(4, 3, 3, seed=11)
    search = RidgeSearch(grid=(0.01, 1.0), max_folds=2, restarts=1, random_state=2)
    first = choose_ridge(seqs, search)
    with remembering(), tally.isolated() as t:
        again = choose_ridge([s.copy() for s in seqs], search)
        other = choose_ridge(seqs, RidgeSearch(grid=(0.01, 1.0), max_folds=2, restarts=1, random_state=3))
    assert again == first
    assert t.calls["choose_ridge_reused"] == 1 and t.calls["choose_ridge"] == 1  # another seed: searched
    assert other.n_folds == 2
    known = ridge.known_choices()
    assert first in known.values()
    with pytest.raises(DataError, match="RidgeChoice"):
        ridge.remember_choices({"k": 0.1})
