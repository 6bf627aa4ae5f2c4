"""select_bic: recovers the true number of states, follows the paper's search, reports failures."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from keylfd.hmm.selection import BicRow, Selection
from keylfd.errors import DataError, InvalidChoiceError
from keylfd.hmm import GaussianHMM, select_bic


def demos(rng, n_states, dim=7, n_seq=10, noise=0.05, min_len=None):
    """Left-to-right demonstrations through well-separated states; lengths n_states..n_states+2."""
    means = rng.normal(size=(n_states, dim)) * 3.0
    seqs = []
    for k in range(n_seq):
        length = n_states + k % 3
        extra = rng.integers(0, n_states, size=length - n_states)
        states = np.sort(np.concatenate([np.arange(n_states), extra]))
        seqs.append(means[states] + noise * rng.normal(size=(length, dim)))
    if min_len is not None:  # drop keyframes so that N has to grow from below the truth
        seqs[0] = seqs[0][:min_len]
    return seqs


def check_table(selection, seqs):
    model, table = selection
    n = sum(len(s) for s in seqs)
    assert table[0].n_states == min(len(s) for s in seqs)
    assert [r.n_states for r in table] == list(range(table[0].n_states, table[0].n_states + len(table)))
    bics = [r.bic for r in table]
    for r in table:
        assert r.bic == pytest.approx(-2 * r.log_likelihood + r.n_params * np.log(n), rel=1e-12)
    # grows while BIC decreases, stops at the first that is not lower
    assert all(b1 < b0 for b0, b1 in zip(bics[:-1], bics[1:-1]))
    best = int(np.argmin(bics))
    assert model.n_states == table[best].n_states
    assert best == len(table) - 1 or bics[-1] >= bics[best]
    assert table[best].log_likelihood == pytest.approx(sum(model.score(X) for X in seqs), rel=1e-9)
    assert table[best].n_params == model.n_free_params()


@pytest.mark.parametrize("true_n", [3, 4])
def test_recovers_true_number_of_states(true_n):
    rng = np.random.default_rng(true_n)
    seqs = demos(rng, true_n, min_len=true_n - 1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        selection = select_bic(seqs, restarts=5, random_state=0)
    check_table(selection, seqs)
    model, table = selection
    assert model.n_states == true_n
    assert len(table) == 3 and table[0].n_states == true_n - 1
    assert all(r.n_failed == 0 for r in table)


def test_paper_sized_43d_goal_data():
    rng = np.random.default_rng(0)
    seqs = demos(rng, 4, dim=43, n_seq=9, noise=0.15)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        selection = select_bic(seqs, random_state=1)
    check_table(selection, seqs)
    assert all(r.n_failed == 0 and np.isfinite(r.bic) for r in selection.table)


def test_deterministic_and_reproducible_from_the_chosen_seed():
    rng = np.random.default_rng(7)
    seqs = demos(rng, 3, n_seq=6, noise=0.5)
    a = select_bic(seqs, restarts=4, random_state=123)
    b = select_bic(seqs, restarts=4, random_state=123)
    assert a.table == b.table
    refit = GaussianHMM(**a.model.get_hyperparams()).fit(seqs)
    assert refit.score(seqs[0]) == a.model.score(seqs[0])


def test_caps_at_distinct_keyframes_and_max_states():
    same = [np.ones((L, 3)) for L in (4, 5)]
    model, table = select_bic(same, restarts=2, random_state=0)
    assert [r.n_states for r in table] == [1] and model.n_states == 1
    rng = np.random.default_rng(0)
    seqs = demos(rng, 4, min_len=1)
    model, table = select_bic(seqs, restarts=2, random_state=0, max_states=2)
    assert [r.n_states for r in table][-1] <= 2 and model.n_states <= 2


def test_numerical_failures_are_reported_not_dropped(monkeypatch):
    rng = np.random.default_rng(3)
    seqs = demos(rng, 3, min_len=2)
    original = GaussianHMM._fit_checked
    calls = {"n": 0}

    def flaky(self, s):
        calls["n"] += 1
        if self.n_states == 2 or calls["n"] % 3 == 0:  # every fit at N=2 fails, a third of the others
            raise np.linalg.LinAlgError("injected")
        return original(self, s)

    monkeypatch.setattr(GaussianHMM, "_fit_checked", flaky)
    model, table = select_bic(seqs, restarts=6, random_state=0)
    assert table[0] == BicRow(2, -np.inf, np.inf, 6, table[0].n_params) and table[0].n_params > 0
    assert all(r.n_failed >= 1 for r in table[1:])
    assert model.n_states == 3

    def broken(self, s):
        raise FloatingPointError("injected")

    monkeypatch.setattr(GaussianHMM, "_fit_checked", broken)
    with pytest.raises(DataError, match="every fit failed"):
        select_bic(seqs, restarts=2, random_state=0, max_states=3)


def test_selection_unpacks_and_bad_arguments():
    rng = np.random.default_rng(0)
    seqs = demos(rng, 2, n_seq=4)
    selection = select_bic(seqs, restarts=2, random_state=0, covariance="diag", n_iter=20)
    assert isinstance(selection, Selection)
    model, table = selection
    assert model is selection.model and model.covariance == "diag" and model.n_iter == 20
    with pytest.raises(DataError, match="restarts"):
        select_bic(seqs, restarts=0)
    with pytest.raises(DataError, match="n_states"):
        select_bic(seqs, n_states=3)
    with pytest.raises(DataError, match="max_states"):
        select_bic(seqs, max_states=0)
    with pytest.raises(InvalidChoiceError):
        select_bic(seqs, covariance="tied")
    with pytest.raises(DataError, match="reg_covar"):
        select_bic(seqs, reg_covar=-1.0)
    with pytest.raises(DataError, match="empty"):
        select_bic([])
    with pytest.raises(DataError, match="random_state"):
        select_bic(seqs, random_state="x")
