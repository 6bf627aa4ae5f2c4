import numpy as np
import pytest

from keylfd.errors import DataError, FormatError, InvalidChoiceError
from keylfd.hmm.features import ChosenFeatures, FeatureSelection, effect_sizes


def _demos(rng, n=8, moves=(0, 3), d=6, shift=5.0):
    """n sequences of 3 keyframes over d features; the ``moves`` features shift by ``shift`` sd
    first -> last."""
    seqs = []
    for _ in range(n):
        x = rng.normal(size=(3, d))
        x[-1, list(moves)] += shift
        seqs.append(x)
    return seqs


def test_effect_size_matches_its_formula_by_hand():
    rng = np.random.default_rng(0)
    seqs = _demos(rng)
    first = np.stack([s[0] for s in seqs])
    last = np.stack([s[-1] for s in seqs])
    j = 3
    expected = abs(last[:, j].mean() - first[:, j].mean()) / np.sqrt(
        (np.var(first[:, j], ddof=1) + np.var(last[:, j], ddof=1)) / 2)
    assert effect_sizes(seqs, "mean")[j] == pytest.approx(expected)

    def mad(a):
        return 1.4826 * np.median(np.abs(a - np.median(a)))

    robust = abs(np.median(last[:, j]) - np.median(first[:, j])) / np.sqrt(
        (mad(first[:, j]) ** 2 + mad(last[:, j]) ** 2) / 2)
    assert effect_sizes(seqs, "median")[j] == pytest.approx(robust)
    assert effect_sizes(seqs)[j] == effect_sizes(seqs, "mean")[j]  # means by default


def test_one_odd_demonstration_hides_a_change_from_means_but_not_from_medians():
    rng = np.random.default_rng(0)
    seqs = _demos(rng, n=9, moves=(2,), shift=5.0)
    seqs[0][-1, 2] -= 5.0  # this teacher's last keyframe caught the object before it changed
    seqs[1][0, 2] += 5.0  # and this first one after
    assert effect_sizes(seqs, "mean")[2] < 3.0 < effect_sizes(seqs, "median")[2]
    assert FeatureSelection(3.0, statistic="median").select(seqs).indices == (2,)


def test_selects_the_features_that_change_and_no_others():
    rng = np.random.default_rng(1)
    chosen = FeatureSelection().select(_demos(rng, n=9))
    assert chosen.indices == (0, 3)
    assert all(e >= 3.0 for e in chosen.effects) and chosen.n_features == 6


def test_at_least_min_and_at_most_max_features():
    rng = np.random.default_rng(2)
    nothing = FeatureSelection(min_features=2).select(_demos(rng, moves=(), shift=0.0))
    assert len(nothing.indices) == 2  # the two largest effects, although none passes
    many = FeatureSelection(max_features=2).select(_demos(rng, moves=(0, 1, 2, 4), shift=[8, 4, 12, 6]))
    assert many.indices == (0, 2)  # the two largest of the four that pass


def test_constant_features_have_no_effect_and_a_clean_step_an_infinite_one():
    seqs = [np.array([[1.0, 0.0, 2.0], [1.0, 1.0, 2.0 + 0.1 * k]]) for k in range(4)]
    d = effect_sizes(seqs)
    assert d[0] == 0.0 and d[1] == np.inf and np.isfinite(d[2])
    assert FeatureSelection().select(seqs).indices[0] == 1


def test_take_names_and_round_trip():
    chosen = ChosenFeatures((1, 4), (3.5, np.inf), 6)
    x = np.arange(12.0).reshape(2, 6)
    assert chosen.take(x).tolist() == [[1.0, 4.0], [7.0, 10.0]]
    assert chosen.names(list("abcdef")) == ["b", "e"] and chosen.names() == ["feature 1", "feature 4"]
    assert ChosenFeatures.from_dict(chosen.as_dict()) == chosen
    with pytest.raises(DataError, match="expected shape"):
        chosen.take(np.zeros((2, 5)))
    with pytest.raises(FormatError, match="features"):
        ChosenFeatures.from_dict({"indices": [4, 1], "effects": [1, 1], "n_features": 6})
    rule = FeatureSelection(2.0, 1, 3, "mean")
    assert FeatureSelection.from_dict(rule.as_dict()) == rule
    # A selection saved before the robust form existed named no statistic: it used means.
    old = {"min_effect": 2.0, "min_features": 1, "max_features": 8}
    assert FeatureSelection.from_dict(old).statistic == "mean"


def test_bad_rules_and_too_few_demonstrations_are_refused():
    with pytest.raises(DataError, match="min_effect"):
        FeatureSelection(min_effect=0.0)
    with pytest.raises(DataError, match="max_features"):
        FeatureSelection(min_features=3, max_features=2)
    with pytest.raises(DataError, match="at least 2"):
        FeatureSelection().select([np.zeros((2, 3))])
    with pytest.raises(InvalidChoiceError, match="'mean', 'median'"):
        FeatureSelection(statistic="trimmed")
    with pytest.raises(InvalidChoiceError, match="statistic"):
        effect_sizes([np.zeros((2, 3))] * 2, "mode")
