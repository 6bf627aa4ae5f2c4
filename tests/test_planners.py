import itertools
from types import SimpleNamespace

import numpy as np
import pytest

from keylfd.execution import planning as planners
from keylfd.errors import DataError, InvalidChoiceError
from test_action import random_model


def _logs(model):
    with np.errstate(divide="ignore"):
        return np.log(model.startprob_), np.log(model.transmat_), np.log(model.endprob_)


def _score(model, states):
    lp, lt, lz = _logs(model)
    return lp[states[0]] + sum(lt[a, b] for a, b in zip(states, states[1:])) + lz[states[-1]]


def brute_viterbi(model, length, start=None):
    """The best score over all state sequences of ``length`` without self-transitions, and all reaching it."""
    n = len(model.startprob_)
    scored = [(_score(model, seq), seq) for seq in itertools.product(range(n), repeat=length)
              if (start is None or seq[0] == start) and all(a != b for a, b in zip(seq, seq[1:]))]
    best = max(s for s, _ in scored)
    return {seq for s, seq in scored if s >= best - 1e-9}, best


def brute_coverage(model, required, max_len):
    """Every sequence without self-transitions of 2..max_len states that visits ``required``."""
    n = len(model.startprob_)
    best, arg = -np.inf, None
    for k in range(2 if n > 1 else 1, max_len + 1):
        for seq in itertools.product(range(n), repeat=k):
            if any(a == b for a, b in zip(seq, seq[1:])) or not set(required) <= set(seq):
                continue
            s = _score(model, seq)
            if s > best + 1e-12:
                best, arg = s, seq
    return arg, best


@pytest.mark.parametrize("seed", range(30))
def test_viterbi_path_equals_brute_force(seed):
    n, length = 2 + seed % 3, 2 + seed % 4
    model = random_model(n, seed, sparsity=0.3 if seed % 2 else 0.0)
    optimal, best = brute_viterbi(model, length)
    got = planners.viterbi_path(model, length)
    if np.isfinite(best):
        assert got.log_prob == pytest.approx(best, abs=1e-9)
        assert got.states in optimal
    else:  # no sequence of that length: the longest shorter one
        assert len(got) < length and np.isfinite(got.log_prob)


@pytest.mark.parametrize("seed", range(5))
def test_viterbi_path_with_a_start_state(seed):
    model = random_model(3, seed)
    optimal, best = brute_viterbi(model, 4, start=1)
    got = planners.viterbi_path(model, 4, start_state=1)
    assert got.states in optimal and got.log_prob == pytest.approx(best, abs=1e-9)


@pytest.mark.parametrize("seed", range(30))
def test_coverage_path_equals_brute_force(seed):
    n = 2 + seed % 3
    model = random_model(n, 100 + seed, sparsity=0.2 if seed % 2 else 0.0)
    rng = np.random.default_rng(seed)
    required = tuple(sorted(rng.choice(n, size=int(rng.integers(0, n + 1)), replace=False).tolist()))
    # The optimum visits each (state, visited subset) node at most once: at most n * 2**|R| states.
    seq, best = brute_coverage(model, required, max_len=min(n * 2 ** len(required), 7))
    try:
        got = planners.coverage_path(model, required)
    except DataError:
        assert seq is None
        return
    assert set(required) <= set(got.states)
    assert got.log_prob == pytest.approx(_score(model, got.states), abs=1e-9)
    assert got.log_prob >= best - 1e-9
    if seq is not None:
        assert got.log_prob == pytest.approx(best, abs=1e-9)


def test_coverage_keeps_the_tilt_that_alg1_cuts_out():
    # Demonstrations: above (0) -> tilt (1) -> above (0) -> retreat (2); Alg. 1 goes 0 -> 2.
    t = np.array([[0.0, 0.5, 0.5], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    model = SimpleNamespace(startprob_=np.array([1.0, 0, 0]), transmat_=t, endprob_=np.array([0.0, 0, 1.0]),
                            means_=np.tile([0, 0, 0, 1.0, 0, 0, 0], (3, 1)))
    info = {"action_lengths": [4, 4, 4], "action_paths": [[0, 1, 0, 2]] * 3}
    assert planners.plan_path(model, info, "alg1").states == (0, 2)
    assert planners.plan_path(model, info, "coverage").states == (0, 1, 0, 2)
    # Four keyframes without self-transitions: 0 1 0 2 is the only one that ends in the retreat.
    assert planners.plan_path(model, info, "viterbi").states == (0, 1, 0, 2)
    # With the retreat absorbing and self-transitions allowed, 0 2 2 2 (0.5) would beat 0 1 0 2 (0.25).
    assert planners.plan_path(model, {**info, "action_lengths": [2]}, "viterbi").states == (0, 2)


def test_structure_defaults_for_skills_saved_without_it():
    assert planners.typical_length({}, 5) == 5
    assert planners.common_states({}, 5) == ()
    info = {"action_lengths": [3, 4, 6], "action_paths": [[0, 1], [1, 2], [1, 0, 1]]}
    assert planners.typical_length(info, 5) == 4
    assert planners.common_states(info, 5) == (0, 1)


def test_planner_names_are_validated():
    model = random_model(3, 0)
    with pytest.raises(InvalidChoiceError, match="'alg1', 'viterbi', 'coverage'"):
        planners.plan_path(model, {}, "shortest")
    with pytest.raises(DataError, match="length"):
        planners.viterbi_path(model, 0)
    with pytest.raises(DataError, match="required"):
        planners.coverage_path(model, [7])
