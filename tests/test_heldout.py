import numpy as np
import pytest

from keylfd.errors import DataError
from keylfd.heldout import MarginRule, bic_fit, heldout_scores, inner_folds, min_minus_margin, sequence_score
from keylfd.hmm import select_bic
from keylfd.monitoring.monitor import running_scores


def two_step(n=5, seed=0):
    rng = np.random.default_rng(seed)
    centres = np.array([[0.0, 0.0], [4.0, 1.0]])
    return [centres + rng.normal(scale=0.3, size=centres.shape) for _ in range(n)]


def test_inner_folds_partition_the_sequences():
    loo = inner_folds(4, 10, random_state=0)
    assert [h.tolist() for _, h, _ in loo] == [[0], [1], [2], [3]]  # K = n: leave-one-out, in order
    assert [t.tolist() for t, _, _ in loo][1] == [0, 2, 3]
    folds = inner_folds(11, 3, random_state=5)
    held = np.concatenate([h for _, h, _ in folds])
    assert len(folds) == 3 and sorted(held.tolist()) == list(range(11))
    for train, h, _ in folds:
        assert sorted(train.tolist() + h.tolist()) == list(range(11))
    assert len({s for _, _, s in folds}) == 3
    assert [s for _, _, s in inner_folds(11, 3, random_state=5)] == [s for _, _, s in folds]
    with pytest.raises(DataError, match="max_folds"):
        inner_folds(5, 1, random_state=0)


def test_heldout_scores_equal_a_brute_force_leave_one_out():
    seqs = two_step(4)
    whole, k = heldout_scores(seqs, sequence_score, bic_fit(restarts=2), max_folds=10, random_state=7)
    running, _ = heldout_scores(seqs, running_scores, bic_fit(restarts=2), max_folds=10, random_state=7)
    assert k == 4
    seeds = [int(c.generate_state(1)[0]) for c in np.random.SeedSequence(7).spawn(5)[1:]]
    for i in range(4):
        model, _ = select_bic([s for j, s in enumerate(seqs) if j != i], restarts=2, random_state=seeds[i])
        assert whole[i] == pytest.approx(model.score(seqs[i]), rel=1e-12)
        np.testing.assert_allclose(running[i], running_scores(model, seqs[i]), rtol=1e-12)


def test_a_fold_that_cannot_be_fitted_is_unscored():
    seqs = two_step(3)

    def fit(train, seed):
        if any(np.array_equal(t, seqs[0]) for t in train):
            raise DataError("every fit failed")
        return select_bic(train, restarts=1, random_state=seed).model

    scores, _ = heldout_scores(seqs, sequence_score, fit, max_folds=10, random_state=0)
    assert scores[0] is not None and scores[1] is None and scores[2] is None


def test_min_minus_margin_rule():
    v = np.array([-10.0, -4.0, -2.0, -1.0])
    # median -3, min -10: margin max(1, 0.5 * 7) = 3.5
    assert min_minus_margin(v) == pytest.approx(-13.5)
    assert min_minus_margin(np.array([-5.0, -5.0]), 0.5, 2.0) == pytest.approx(-7.0)
    assert MarginRule(rel_margin=1.0, abs_margin=0.0).threshold(v) == pytest.approx(-17.0)
    with pytest.raises(DataError, match="finite"):
        min_minus_margin(np.array([-1.0, -np.inf]))
    with pytest.raises(DataError, match="rel_margin"):
        MarginRule(rel_margin=-1.0)
    with pytest.raises(DataError, match="max_folds"):
        MarginRule(max_folds=1)
