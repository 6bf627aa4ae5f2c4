"""The fit tally (keylfd.tally) and the content-keyed memos of selections and k-means runs."""

from __future__ import annotations

import numpy as np
import pytest

from keylfd import tally
from keylfd.hmm import GaussianHMM, select_bic
from keylfd.tally import remembering
from keylfd.hmm._kmeans import lloyd, lloyd_memo


def _seqs(seed: int, n: int = 4, length: int = 4, dim: int = 3) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    return [np.cumsum(rng.normal(size=(length, dim)), axis=0) for _ in range(n)]


def test_selections_and_fits_are_counted_and_a_repeat_is_recognised():
    seqs = _seqs(1)
    with tally.isolated() as t:
        tables = [select_bic(seqs, restarts=3, random_state=5).table,
                  select_bic(seqs, restarts=3, random_state=5).table,  # the same computation again
                  select_bic(seqs, restarts=3, random_state=6).table,  # another seed: another computation
                  select_bic(seqs, restarts=3, random_state=None).table]  # not reproducible: no key
    s = t.summary()
    assert s["select_bic"]["calls"] == 4 and s["select_bic"]["keyed"] == 3
    assert s["select_bic"]["distinct"] == 2 and s["select_bic"]["repeated"] == 1
    assert s["baum_welch"]["calls"] == sum(3 * len(table) for table in tables)  # every restart at every N
    assert s["select_bic"]["seconds"] > 0


def test_isolated_does_not_leak_and_merge_adds_once():
    before = tally.current().copy()
    with tally.isolated() as inner:
        select_bic(_seqs(2), restarts=1, random_state=0)
    assert tally.current().since(before).calls["select_bic"] == 0
    tally.merge(inner)
    done = tally.current().since(before)
    assert done.calls["select_bic"] == 1
    assert done.summary(earlier=before)["select_bic"]["redundant"] == 0


def test_already_done_and_redundant_against_an_earlier_tally():
    seqs = _seqs(3)
    with tally.isolated() as earlier:
        select_bic(seqs, restarts=1, random_state=0)
    with tally.isolated() as later:
        select_bic(seqs, restarts=1, random_state=0)
        select_bic(seqs, restarts=1, random_state=0)
        select_bic(seqs, restarts=1, random_state=1)
    s = later.summary(earlier=earlier)["select_bic"]
    assert (s["already_done"], s["repeated"], s["redundant"]) == (2, 1, 2)


def test_content_key_depends_on_every_input():
    seqs = _seqs(4)
    key = tally.content_key(seqs, 0, {"restarts": 2})
    assert key == tally.content_key([s.copy() for s in seqs], 0, {"restarts": 2})
    other = [s.copy() for s in seqs]
    other[1][2, 0] = np.nextafter(other[1][2, 0], np.inf)
    keys = {key, tally.content_key(other, 0, {"restarts": 2}), tally.content_key(seqs, 1, {"restarts": 2}),
            tally.content_key(seqs, 0, {"restarts": 3}), tally.content_key(seqs[:3], 0, {"restarts": 2}),
            tally.content_key([s.reshape(2, -1) for s in seqs], 0, {"restarts": 2})}
    assert len(keys) == 6
    assert tally.content_key(seqs, None, {}) is None
    assert tally.content_key(seqs, np.random.default_rng(0), {}) is None


def _same_model(a: GaussianHMM, b: GaussianHMM) -> bool:
    pa, pb = a.get_params_arrays(), b.get_params_arrays()
    return pa.keys() == pb.keys() and all(pa[k].tobytes() == pb[k].tobytes() for k in pa)


def test_a_remembered_selection_is_the_one_computed_and_a_fresh_copy():
    seqs = _seqs(5)
    fresh = select_bic(seqs, restarts=2, random_state=9, reg_covar=0.1)
    with remembering(), tally.isolated() as t:
        first = select_bic(seqs, restarts=2, random_state=9, reg_covar=0.1)
        second = select_bic(seqs, restarts=2, random_state=9, reg_covar=0.1)
    assert t.calls["select_bic_reused"] == 2 and t.calls["select_bic"] == 0
    assert _same_model(first.model, fresh.model) and first.table == fresh.table
    assert first.model is not second.model and first.model is not fresh.model
    first.model.means_ = first.model.means_ + 1.0  # changing one copy changes no other
    assert _same_model(second.model, fresh.model)


def test_outside_remembering_a_selection_is_always_computed(monkeypatch):
    seqs = _seqs(6)
    select_bic(seqs, restarts=1, random_state=0)

    def broken(self, s):
        raise FloatingPointError("injected")

    monkeypatch.setattr(GaussianHMM, "_fit_checked", broken)
    with pytest.raises(Exception, match="every fit failed"):
        select_bic(seqs, restarts=1, random_state=0)


def test_kmeans_memo_returns_lloyds_result_read_only():
    rng = np.random.default_rng(0)
    Z, init = rng.normal(size=(30, 4)), rng.normal(size=(3, 4))
    labels, centers = lloyd_memo(Z, init)
    ref_labels, ref_centers = lloyd(Z, init)
    assert labels.tobytes() == ref_labels.tobytes() and centers.tobytes() == ref_centers.tobytes()
    again = lloyd_memo(Z.copy(), init.copy())
    assert again[0] is labels and not labels.flags.writeable
    other = lloyd_memo(Z, init + 1e-12)
    assert other[1] is not centers
