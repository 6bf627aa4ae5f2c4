"""GaussianHMM against brute-force path enumeration, hmmlearn, closed forms and bad input."""

from __future__ import annotations

import itertools
import json
import warnings

import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from keylfd.hmm import _em as hmm_em
from keylfd.errors import DataError, FormatError, InvalidChoiceError, KeylfdError, NotFittedError
from keylfd.hmm import GaussianHMM


def random_model(rng, N, D, *, end=True, diag=False, zeros=False):
    pi = rng.dirichlet(np.ones(N))
    T = rng.dirichlet(np.ones(N), size=N)
    if zeros:  # left-to-right: exercises the exact handling of log 0
        T = np.triu(T)
        T /= T.sum(axis=1, keepdims=True)
    zeta = rng.uniform(0.05, 1.0, size=N) if end else None
    means = rng.normal(size=(N, D)) * 2
    if diag:
        covars = rng.uniform(0.2, 2.0, size=(N, D))
    else:
        A = rng.normal(size=(N, D, D))
        covars = A @ A.transpose(0, 2, 1) + 0.3 * np.eye(D)
    return pi, T, zeta, means, covars


def full_covars(covars):
    return covars if covars.ndim == 3 else np.einsum("nd,de->nde", covars, np.eye(covars.shape[1]))


def brute_force_paths(X, pi, T, zeta, means, covars):
    """log P(path, X) for every state path (scipy densities, plain loops)."""
    N = len(pi)
    covars = full_covars(covars)
    logb = np.array([[multivariate_normal(means[i], covars[i]).logpdf(x) for i in range(N)] for x in X])
    with np.errstate(divide="ignore"):
        lpi, lT = np.log(pi), np.log(T)
        lz = np.zeros(N) if zeta is None else np.log(zeta)
    paths = list(itertools.product(range(N), repeat=len(X)))
    logp = np.array([lpi[p[0]] + sum(lT[a, b] for a, b in zip(p, p[1:])) + logb[range(len(X)), p].sum()
                     + lz[p[-1]] for p in paths])
    return paths, logp


def left_to_right(rng, dim, n_seq=9, n_states=4, noise=0.15, spread=2.0, with_states=False):
    """Demonstrations of 4-6 keyframes visiting n_states Gaussian states in order (some twice)."""
    means = rng.normal(size=(n_states, dim)) * spread
    seqs, paths = [], []
    for k in range(n_seq):
        length = n_states + k % 3
        extra = rng.integers(0, n_states, size=length - n_states)
        states = np.sort(np.concatenate([np.arange(n_states), extra]))
        seqs.append(means[states] + noise * rng.normal(size=(length, dim)))
        paths.append(states)
    return (seqs, paths) if with_states else seqs


@pytest.mark.parametrize("end", [True, False])
@pytest.mark.parametrize("diag", [False, True])
def test_score_forward_predict_equal_brute_force(end, diag):
    rng = np.random.default_rng(3 + 2 * end + diag)
    for trial in range(6):
        N, D, L = rng.integers(1, 5), rng.integers(1, 4), rng.integers(1, 6)
        params = random_model(rng, N, D, end=end, diag=diag, zeros=trial % 2 == 1)
        model = GaussianHMM.from_params(*params)
        X = rng.normal(size=(L, D)) * 2
        paths, logp = brute_force_paths(X, *params)
        expected = logsumexp(logp)
        assert model.score(X) == pytest.approx(expected, rel=1e-10, abs=1e-10)
        alpha = model.forward(X)
        lz = 0.0 if params[2] is None else np.log(params[2])
        assert logsumexp(alpha[-1] + lz) == pytest.approx(expected, rel=1e-10, abs=1e-10)
        # α at the last frame is the path sum restricted to each final state, without ζ
        for i in range(N):
            mask = np.array([p[-1] == i for p in paths])
            ends_in_i = logsumexp(logp[mask]) - (lz[i] if end else 0.0)
            assert alpha[-1, i] == pytest.approx(ends_in_i, rel=1e-10, abs=1e-9)
        assert tuple(model.predict(X)) == paths[int(np.argmax(logp))]
        covs = full_covars(params[4])
        emis = np.array([[multivariate_normal(params[3][i], covs[i]).logpdf(x) for i in range(N)] for x in X])
        np.testing.assert_allclose(model.log_emission(X), emis, rtol=1e-10, atol=1e-10)


def test_impossible_sequence_scores_minus_inf_not_nan():
    pi, T = np.array([1.0, 0.0]), np.array([[0.0, 1.0], [0.0, 1.0]])
    model = GaussianHMM.from_params(pi, T, np.array([1.0, 0.0]), np.zeros((2, 1)), np.ones((2, 1, 1)))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert model.score(np.zeros((2, 1))) == -np.inf  # must end in state 1, which has ζ = 0
        assert np.isfinite(model.score(np.zeros((1, 1))))
        fitted = GaussianHMM(2, random_state=0).fit([np.array([[0.0, 1.0], [1.0, 0.0], [2.0, 2.0]])])
        for huge in (1e200, -1e300, 1.7e308):
            X = np.array([[0.0, 1.0], [huge, -huge]])
            assert fitted.score(X) == -np.inf
            assert not np.isnan(fitted.forward(X)).any() and not np.isnan(fitted.log_emission(X)).any()
            assert len(fitted.predict(X)) == 2


@pytest.mark.parametrize("diag", [False, True])
def test_without_endprob_matches_hmmlearn(diag):
    hmm = pytest.importorskip("hmmlearn.hmm", reason="hmmlearn is the independent reference (test extra)")
    rng = np.random.default_rng(11)
    for _ in range(5):
        N, D = rng.integers(1, 5), rng.integers(1, 6)
        pi, T, _, means, covars = random_model(rng, N, D, end=False, diag=diag)
        ours = GaussianHMM.from_params(pi, T, None, means, covars)
        ref = hmm.GaussianHMM(N, covariance_type="diag" if diag else "full", init_params="", params="")
        ref.n_features = D
        ref.startprob_, ref.transmat_, ref.means_, ref.covars_ = pi, T, means, covars
        for L in (1, 3, 7):
            X = rng.normal(size=(L, D)) * 2
            assert ours.score(X) == pytest.approx(ref.score(X), rel=1e-10, abs=1e-10)
        assert ours.n_free_params() == sum(ref._get_n_fit_scalars_per_param().values())


def test_e_step_posteriors_match_brute_force_with_terminal_term():
    rng = np.random.default_rng(5)
    N, D = 3, 2
    pi, T, zeta, means, covars = random_model(rng, N, D)
    zeta = zeta / zeta.sum()
    seqs = [rng.normal(size=(L, D)) for L in (1, 3, 4)]
    batch = hmm_em.Batch.from_sequences(seqs)
    psi, c = 0.7, 0.3
    gamma, xi, _, logP, objective = hmm_em._e_step(batch, hmm_em.Params(pi, T, zeta, means, covars), psi, c)
    offset, xi_ref, total = 0, np.zeros((N, N)), 0.0
    for k, X in enumerate(seqs):
        paths, logp = brute_force_paths(X, pi, T, zeta, means, covars)
        lp = logsumexp(logp)
        w = np.exp(logp - lp)
        assert logP[k] == pytest.approx(lp, rel=1e-12)
        for t in range(len(X)):
            ref = [w[[p[t] == i for p in paths]].sum() for i in range(N)]
            np.testing.assert_allclose(gamma[offset + t], ref, rtol=1e-10, atol=1e-12)
        for p, wp in zip(paths, w):
            for a, b in zip(p, p[1:]):
                xi_ref[a, b] += wp
        offset += len(X)
        total += lp
    np.testing.assert_allclose(xi, xi_ref, rtol=1e-10, atol=1e-12)
    prior = c * (np.log(pi).sum() + np.log(T).sum() + np.log(zeta).sum())
    prior -= 0.5 * psi * sum(np.trace(np.linalg.inv(S)) for S in covars)
    assert objective == pytest.approx(total + prior, rel=1e-12)


def test_m_step_reseeds_a_state_without_responsibility():
    rng = np.random.default_rng(1)
    seqs = [rng.normal(size=(3, 2)), rng.normal(size=(4, 2)) + 10.0]
    batch = hmm_em.Batch.from_sequences(seqs)
    gamma = np.zeros((7, 3))
    gamma[:, 0], gamma[3:, 1] = 1.0, 0.0
    gamma[3:, 0], gamma[3:, 1] = 0.0, 1.0  # state 2 explains nothing
    logB = np.zeros((7, 3))
    logB[5] = -50.0  # frame 5 is explained worst
    prev = hmm_em.Params(np.full(3, 1 / 3), np.full((3, 3), 1 / 3), np.full(3, 1 / 3),
                         rng.normal(size=(3, 2)), np.array([np.eye(2) * (i + 1) for i in range(3)]))
    p, reseeded = hmm_em._m_step(batch, gamma, np.zeros((3, 3)), logB, 0.1, 0.01, prev,
                                 np.ones(3, dtype=bool))
    assert list(reseeded) == [2]
    np.testing.assert_array_equal(p.means[2], batch.Z[5])
    np.testing.assert_allclose(p.covars[2], p.covars[:2].mean(axis=0))
    for a in (p.pi, p.T, p.zeta, p.means, p.covars):
        assert np.isfinite(a).all()
    np.testing.assert_allclose(p.T.sum(axis=1), 1.0)
    # a state already re-seeded once keeps its previous Gaussian (cannot oscillate)
    q, reseeded = hmm_em._m_step(batch, gamma, np.zeros((3, 3)), logB, 0.1, 0.01, prev,
                                 np.zeros(3, dtype=bool))
    assert reseeded.size == 0
    np.testing.assert_array_equal(q.means[2], prev.means[2])
    np.testing.assert_array_equal(q.covars[2], prev.covars[2])
    np.testing.assert_array_equal(q.means[:2], p.means[:2])


def test_one_state_fit_is_the_closed_form():
    """N = 1: μ is the data mean and Σ the ML covariance plus the ridge reg_covar · scale².

    Both in original units.
    """
    rng = np.random.default_rng(8)
    seqs = [rng.normal(size=(L, 3)) * [1.0, 10.0, 0.1] + [0.0, 5.0, -1.0] for L in (2, 5, 3)]
    X = np.concatenate(seqs)
    model = GaussianHMM(1, reg_covar=0.05).fit(seqs)
    np.testing.assert_allclose(model.means_[0], X.mean(axis=0), rtol=1e-12)
    expected = np.cov(X.T, bias=True) + 0.05 * np.diag(X.std(axis=0) ** 2)
    np.testing.assert_allclose(model.covars_[0], expected, rtol=1e-10)
    np.testing.assert_allclose([model.startprob_, model.endprob_, model.transmat_[0]], 1.0)
    ref = sum(multivariate_normal(X.mean(axis=0), expected).logpdf(s).sum() for s in seqs)
    assert model.log_likelihood_ == pytest.approx(ref, rel=1e-10)


@pytest.mark.parametrize("covariance", ["full", "diag"])
def test_fitted_model_scores_in_original_units(covariance):
    rng = np.random.default_rng(2)
    seqs = [s * [100.0, 0.01, 1.0, 3.0] + [1e3, 0, -5, 2] for s in left_to_right(rng, 4)]
    model = GaussianHMM(3, covariance=covariance, random_state=0).fit(seqs)
    covars = model.covars_ if covariance == "full" else np.diagonal(model.covars_, axis1=1, axis2=2)
    twin = GaussianHMM.from_params(model.startprob_, model.transmat_, model.endprob_, model.means_, covars)
    for X in seqs + [rng.normal(size=(3, 4)) * 50]:
        assert model.score(X) == pytest.approx(twin.score(X), rel=1e-9, abs=1e-9)
        np.testing.assert_allclose(model.forward(X), twin.forward(X), rtol=1e-9, atol=1e-8)
    assert model.log_likelihood_ == pytest.approx(sum(model.score(X) for X in seqs), rel=1e-10)
    # the recorded objective of the final parameters = log L + the log prior (standardised covariances)
    s = model.feature_scale_
    psi = model.reg_covar * sum(len(X) for X in seqs) / model.n_states
    probs = (model.startprob_, model.transmat_, model.endprob_)
    prior = model.pseudocount * sum(np.log(p).sum() for p in probs)
    prior -= 0.5 * psi * sum(np.trace(np.linalg.inv(S / np.outer(s, s))) for S in model.covars_)
    assert model.history_[-1] == pytest.approx(model.log_likelihood_ + prior, rel=1e-9)
    if covariance == "diag":
        off = model.covars_[:, ~np.eye(4, dtype=bool)]
        assert np.all(off == 0)


@pytest.mark.parametrize("covariance", ["full", "diag"])
def test_baum_welch_objective_never_decreases(covariance):
    rng = np.random.default_rng(4)
    iterations = 0
    for seed in range(6):
        # overlapping: many iterations
        seqs = left_to_right(rng, 3, n_seq=8, n_states=3, noise=0.8, spread=1.0)
        model = GaussianHMM(4, covariance=covariance, n_iter=60, tol=0.0, random_state=seed).fit(seqs)
        hist = np.array(model.history_)
        assert model.n_reseeds_ == 0
        assert np.all(np.diff(hist) >= -1e-8 * np.abs(hist[1:])), np.diff(hist).min()
        iterations += model.n_iter_
    assert iterations > 100  # the property was exercised, not just a converged first step


def test_dying_states_are_reseeded_at_most_once_and_the_objective_only_drops_there():
    rng = np.random.default_rng(0)
    # unstructured 3-D frames plus 40 constant features: one broad state explains everything
    seqs = [np.hstack([rng.normal(size=(5, 3)), np.ones((5, 40))]) for _ in range(9)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        model = GaussianHMM(5, random_state=3, n_iter=50).fit(seqs)
    assert 0 < model.n_reseeds_ <= 5
    drops = np.count_nonzero(np.diff(model.history_) < -1e-8 * np.abs(model.history_[1:]))
    assert drops <= model.n_reseeds_
    assert np.isfinite(model.score(seqs[0])) and np.isfinite(model.covars_).all()


def test_paper_sized_43d_and_degenerate_data_fit_cleanly():
    rng = np.random.default_rng(0)
    seqs43 = left_to_right(rng, 43)
    const = [np.hstack([s[:, :5], np.full((len(s), 3), 2.5)]) for s in left_to_right(rng, 5)]
    same = [np.tile(np.arange(6.0), (L, 1)) for L in (4, 5, 6)]
    single = [rng.normal(size=(1, 7)) for _ in range(9)]
    cases = [(seqs43, 4), (seqs43, 6), (const, 4), (same, 3), (single, 3), ([rng.normal(size=(2, 3))], 5),
             (single[:1], 2)]
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for covariance in ("full", "diag"):
            for seqs, N in cases:
                model = GaussianHMM(N, covariance=covariance, random_state=1).fit(seqs)
                for name in ("startprob_", "transmat_", "endprob_", "means_", "covars_"):
                    assert np.isfinite(getattr(model, name)).all(), name
                assert np.all(model.transmat_ > 0) and np.all(model.endprob_ > 0)
                np.testing.assert_allclose(model.transmat_.sum(axis=1), 1.0)
                assert model.endprob_.sum() == pytest.approx(1.0)
                scores = [model.score(X) for X in seqs]
                assert np.all(np.isfinite(scores)) and np.isfinite(model.log_likelihood_)
                assert np.isfinite(model.score(seqs[0] + 1.0))
                assert np.isfinite(model.history_).all()
    const_model = GaussianHMM(4, random_state=1).fit(const)
    assert np.all(const_model.feature_scale_[5:] == 1.0)
    np.testing.assert_allclose(const_model.means_[:, 5:], 2.5)


def test_separated_states_are_recovered_with_left_to_right_structure():
    rng = np.random.default_rng(9)
    seqs, truth = left_to_right(rng, 7, n_seq=10, noise=0.05, with_states=True)
    # a single k-means start may merge two states; the best of a few (as select_bic does) must not
    model = max((GaussianHMM(4, random_state=s).fit(seqs) for s in range(5)), key=lambda m: m.log_likelihood_)
    found = np.concatenate([model.predict(X) for X in seqs])
    true = np.concatenate(truth)
    relabel = {t: found[true == t][0] for t in range(4)}
    assert len(set(relabel.values())) == 4
    np.testing.assert_array_equal(found, [relabel[t] for t in true])
    assert model.startprob_[relabel[0]] > 0.95 and model.endprob_[relabel[3]] > 0.95
    np.testing.assert_allclose(model.means_[[relabel[t] for t in range(4)]],
                               [np.concatenate(seqs)[true == t].mean(axis=0) for t in range(4)], atol=1e-6)


@pytest.mark.parametrize("covariance", ["full", "diag"])
@pytest.mark.parametrize("end", [True, False])
def test_array_round_trip_is_bit_identical(covariance, end):
    rng = np.random.default_rng(6)
    seqs = left_to_right(rng, 5)
    if end:
        model = GaussianHMM(3, covariance=covariance, random_state=7).fit(seqs)
    else:
        pi, T, _, means, covars = random_model(rng, 3, 5, end=False, diag=covariance == "diag")
        model = GaussianHMM.from_params(pi, T, None, means, covars)
    hyper, arrays = model.get_hyperparams(), model.get_params_arrays()
    assert all(a.dtype == np.float64 for a in arrays.values())
    # through JSON, as Skill.save may store them
    hyper = json.loads(json.dumps(hyper))
    as_json = json.loads(json.dumps({k: a.tolist() for k, a in arrays.items()}))
    arrays = {k: np.array(v) for k, v in as_json.items()}
    back = GaussianHMM.from_arrays(hyper, arrays)
    assert back.has_endprob_ == model.has_endprob_ and back.covariance == model.covariance
    for X in seqs:
        assert back.score(X) == model.score(X)
        np.testing.assert_array_equal(back.forward(X), model.forward(X))
    assert back.n_free_params() == model.n_free_params()


def test_n_free_params():
    rng = np.random.default_rng(1)
    full = GaussianHMM.from_params(*random_model(rng, 3, 4))
    diag = GaussianHMM.from_params(*random_model(rng, 3, 4, diag=True))
    plain = GaussianHMM.from_params(*random_model(rng, 3, 4, end=False))
    assert full.n_free_params() == 2 + 6 + 2 + 12 + 30
    assert diag.n_free_params() == 2 + 6 + 2 + 12 + 12
    assert plain.n_free_params() == 2 + 6 + 0 + 12 + 30


def test_sample_path_stops_by_endprob_and_samples_emissions():
    T = np.array([[0.5, 0.5, 0.0], [0.0, 0.5, 0.5], [0.0, 0.0, 1.0]])
    means = np.array([[0.0, 0.0], [5.0, 0.0], [0.0, 5.0]])
    covars = np.array([[[1.0, 0.5], [0.5, 1.0]], [[2.0, 0.0], [0.0, 0.5]], [[0.3, -0.1], [-0.1, 0.2]]])
    model = GaussianHMM.from_params([1.0, 0.0, 0.0], T, [0.0, 0.0, 1.0], means, covars)
    rng = np.random.default_rng(0)
    lengths = []
    for _ in range(300):
        path = model.sample_path(rng)
        assert path[0] == 0 and path[-1] == 2 and np.all(np.diff(path) >= 0)
        assert np.count_nonzero(path == 2) == 1  # ζ[2] = 1: stops on reaching state 2
        lengths.append(len(path))
    # visits: 0 and 1 geometric(1/2) (mean 2 each), 2 once
    assert np.mean(lengths) == pytest.approx(5.0, abs=0.3)
    assert len(GaussianHMM.from_params([1, 0, 0], T, None, means, covars).sample_path(rng, max_len=17)) == 17
    X, path = model.sample(rng, path=np.full(4000, 2))
    np.testing.assert_allclose(X.mean(axis=0), means[2], atol=0.05)
    np.testing.assert_allclose(np.cov(X.T), covars[2], atol=0.05)


def test_assigning_a_parameter_invalidates_the_cache():
    rng = np.random.default_rng(2)
    params = random_model(rng, 2, 2)
    model = GaussianHMM.from_params(*params)
    X = rng.normal(size=(3, 2))
    before = model.score(X)
    with pytest.raises(ValueError):
        model.means_[0, 0] = 1.0  # read-only: in-place edits would bypass the cache
    model.means_ = params[3] + 1.0
    moved = GaussianHMM.from_params(*params[:3], params[3] + 1.0, params[4])
    assert model.score(X) == pytest.approx(moved.score(X))
    assert model.score(X) != before


def test_bad_input_raises_keylfd_errors():
    rng = np.random.default_rng(0)
    good = [rng.normal(size=(4, 3)), rng.normal(size=(5, 3))]
    model = GaussianHMM(2)
    for bad, needle in [([], "empty"), ([good[0], np.zeros((0, 3))], "sequences[1]: has 0 keyframes"),
                        ([good[0], rng.normal(size=(4, 2))], "sequences[1]: has 2 features, expected 3"),
                        ([good[0], np.full((2, 3), np.nan)], "sequences[1]: keyframe 0, feature 0"),
                        ([good[0], np.array([[0, np.inf, 0]])], "feature 1 is inf"),
                        (good[0], "list of arrays"), ([np.zeros(3)], "2-D"), ([[[1, 2], [3]]], "numeric")]:
        with pytest.raises(DataError, match=needle.replace("[", r"\[").replace("]", r"\]")):
            model.fit(bad)
    with pytest.raises(NotFittedError):
        model.score(good[0])
    with pytest.raises(NotFittedError):
        model.means_
    with pytest.raises(NotFittedError):
        model.n_free_params()
    model.fit(good)
    with pytest.raises(DataError, match="X: has 4 features, expected 3"):
        model.score(np.zeros((2, 4)))
    with pytest.raises(DataError, match="X: has 0 keyframes"):
        model.forward(np.zeros((0, 3)))
    with pytest.raises(DataError, match="non|finite"):
        model.log_emission(np.array([[0.0, np.nan, 0.0]]))
    with pytest.raises(InvalidChoiceError):
        GaussianHMM(2, covariance="spherical")
    for kwargs in ({"n_states": 0}, {"n_states": 2.5}, {"n_states": 2, "reg_covar": 0.0},
                   {"n_states": 2, "pseudocount": -1.0}, {"n_states": 2, "tol": float("nan")},
                   {"n_states": 2, "n_iter": 0}, {"n_states": 2, "random_state": "seed"}):
        with pytest.raises(DataError):
            GaussianHMM(**kwargs)
    pi, T, zeta, means, covars = random_model(rng, 2, 2)
    with pytest.raises(DataError, match="transmat"):
        GaussianHMM.from_params(pi, T * 1.1, zeta, means, covars)
    with pytest.raises(DataError, match="startprob"):
        GaussianHMM.from_params([0.2, 0.2], T, zeta, means, covars)
    with pytest.raises(DataError, match="endprob"):
        GaussianHMM.from_params(pi, T, [-0.1, 0.5], means, covars)
    with pytest.raises(DataError, match="positive definite"):
        GaussianHMM.from_params(pi, T, zeta, means, np.array([np.eye(2), -np.eye(2)]))
    with pytest.raises(DataError, match="symmetric"):
        GaussianHMM.from_params(pi, T, zeta, means, np.array([np.eye(2), [[1.0, 0.5], [0.0, 1.0]]]))
    with pytest.raises(DataError, match="covars"):
        GaussianHMM.from_params(pi, T, zeta, means, np.ones((2, 3)))
    fitted = GaussianHMM.from_params(pi, T, zeta, means, covars)
    arrays = fitted.get_params_arrays()
    with pytest.raises(FormatError, match="missing"):
        GaussianHMM.from_arrays(fitted.get_hyperparams(), {k: v for k, v in arrays.items() if k != "covars"})
    with pytest.raises(FormatError):
        GaussianHMM.from_arrays({"n_states": 2, "colour": "red"}, arrays)
    with pytest.raises(FormatError, match="feature_scale"):
        GaussianHMM.from_arrays(fitted.get_hyperparams(), {**arrays, "feature_scale": np.ones(3)})
    with pytest.raises(DataError):
        fitted.sample_path(max_len=0)
    assert issubclass(DataError, KeylfdError)


def test_marginal_is_the_density_of_the_feature_subset():
    from scipy.stats import multivariate_normal

    rng = np.random.default_rng(5)
    X = [rng.normal(size=(6, 4)) * [1.0, 100.0, 0.01, 5.0] for _ in range(4)]
    model = GaussianHMM(2, random_state=0).fit(X)
    f = [3, 1]
    sub = model.marginal(f)
    q = X[0][:2, f]
    for i in range(2):  # independent oracle: scipy's Gaussian on the sub-mean and sub-covariance
        ref = multivariate_normal(model.means_[i, f], model.covars_[i][np.ix_(f, f)]).logpdf(q)
        np.testing.assert_allclose(sub.log_emission(q)[:, i], ref, rtol=1e-10)
    np.testing.assert_array_equal(sub.transmat_, model.transmat_)
    with pytest.raises(DataError, match="features"):
        model.marginal([0, 0])
    with pytest.raises(DataError, match="features"):
        model.marginal([4])
