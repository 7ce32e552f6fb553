"""Forest snapshot: round trip, validation, shared inference equals the in-memory model."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from services.env.taxi import Taxi
from services.learner.texplore import TexploreModel
from shared.forest import inference
from shared.forest.format import ForestSnapshot
from shared.forest.inference import Prediction, seed_sampler
from shared.transition import Transition


@pytest.fixture(scope="module")
def model() -> TexploreModel:
    env = Taxi(seed=5)
    s, _ = env.reset()
    rng = np.random.default_rng(5)
    m = TexploreModel(env.spec, seed=1)
    for _ in range(800):
        a = int(rng.integers(6))
        s2, r, term, _, _ = env.step(a)
        m.add(Transition(s, a, r, s2, term))
        s = s2 if not term else env.reset()[0]
    return m


def _queries(n: int = 150) -> list[tuple[list[int], int]]:
    rng = np.random.default_rng(0)
    return [([int(rng.integers(5)), int(rng.integers(5)), int(rng.integers(5)),
              int(rng.integers(4))], int(rng.integers(6))) for _ in range(n)]


def test_round_trip(model: TexploreModel) -> None:
    snap = model.snapshot()
    back = ForestSnapshot.from_dict(snap.to_dict())
    for k, v in snap.to_dict().items():
        assert np.array_equal(np.asarray(v), np.asarray(back.to_dict()[k])), k
    for s, a in _queries(20):
        assert inference.predict(back, s, a).reward == inference.predict(snap, s, a).reward


def _assert_same_prediction(want: Prediction, got: Prediction) -> None:
    for f in range(4):
        assert np.allclose(want.values[f], got.values[f])
        assert np.allclose(want.probs[f], got.probs[f])
    assert math.isclose(want.reward, got.reward, abs_tol=1e-12)
    assert math.isclose(want.term_prob, got.term_prob, abs_tol=1e-12)
    assert math.isclose(want.disagreement, got.disagreement, abs_tol=1e-12)
    assert math.isclose(want.confidence, got.confidence, abs_tol=1e-12)


def test_snapshot_inference_equals_the_model(model: TexploreModel) -> None:
    snap = model.snapshot()
    for s, a in _queries():
        _assert_same_prediction(model.predict(s, a), inference.predict(snap, s, a))


def test_sampler_follows_the_predicted_distribution(model: TexploreModel) -> None:
    snap = model.snapshot()
    seed_sampler(3)
    s, a = [2, 2, 4, 1], 0
    pred = inference.predict(snap, s, a)
    n = 4000
    rows = np.array([inference.sample(snap, s, a)[0][0] for _ in range(n)])
    for v, p in zip(pred.values[0], pred.probs[0], strict=True):
        assert abs((rows == v).mean() - p) < 4 * math.sqrt(p * (1 - p) / n) + 1e-9
    _, r, _ = inference.sample(snap, s, a)
    assert r == pred.reward


def test_novelty_is_the_nearest_scaled_l1_distance(model: TexploreModel) -> None:
    snap = model.snapshot()
    spans = snap.highs - snap.lows
    for s, a in _queries(30):
        rows = snap.visit_states[snap.visit_start[a]:snap.visit_start[a + 1]]
        want = (np.abs(rows - np.array(s)) / spans).sum(axis=1).min() if len(rows) else 4.0
        assert math.isclose(inference.novelty(snap, s, a), want, abs_tol=1e-12)


def test_empty_model_snapshot() -> None:
    snap = TexploreModel(Taxi().spec).snapshot()
    back = ForestSnapshot.from_dict(snap.to_dict())
    pred = inference.predict(back, [0, 0, 0, 1], 2)
    assert pred.reward == -0.001 and pred.term_prob == 0.0
    assert [v.tolist() for v in pred.values] == [[0.0], [0.0], [0.0], [1.0]]


def _broken(d: dict, key: str, value) -> dict:
    out = dict(d)
    out[key] = value
    return out


def test_from_dict_rejects_bad_data(model: TexploreModel) -> None:
    d = model.snapshot().to_dict()
    internal = int(np.nonzero(d["node_leaf"] < 0)[0][0])
    back = d["node_true"].copy()
    back[internal] = internal  # a cycle
    probs = d["leaf_probs"] * 0.5
    neg = d["leaf_probs"].copy()
    neg[0] = -0.1
    feat = d["node_feature"].copy()
    feat[internal] = 99
    cases = {
        "lacks": {k: v for k, v in d.items() if k != "leaf_probs"},
        "tree_root": _broken(d, "tree_root", d["tree_root"][:, :2]),
        "preorder": _broken(d, "node_true", back),
        "sum to 1": _broken(d, "leaf_probs", probs),
        "[0, 1]": _broken(d, "leaf_probs", neg),
        "node_feature": _broken(d, "node_feature", feat),
        "dtype": _broken(d, "node_true", d["node_true"].astype(np.float64)),
        "integer": _broken(d, "dim", True),
        "visit_start": _broken(d, "visit_start", d["visit_start"][:-1]),
        "finite": _broken(d, "leaf_values", np.full_like(d["leaf_values"], np.nan)),
        "shape": _broken(d, "node_kind", d["node_kind"][:-1]),
    }
    for reason, bad in cases.items():
        with pytest.raises(ValueError, match=re.escape(reason)):
            ForestSnapshot.from_dict(bad)


def test_visit_counts_count_each_pair_and_are_optional(model: TexploreModel) -> None:
    snap = model.snapshot()
    raw_s, raw_a = np.array(model._raw["s"]), np.array(model._raw["a"])  # noqa: SLF001
    assert snap.visit_counts.sum() == model.num_experiences
    for a in range(snap.num_actions):
        rows = snap.visit_states[snap.visit_start[a]:snap.visit_start[a + 1]]
        counts = snap.visit_counts[snap.visit_start[a]:snap.visit_start[a + 1]]
        for row, c in zip(rows[:5], counts[:5], strict=False):
            assert c == np.sum((raw_a == a) & np.all(raw_s == row, axis=1))
    d = snap.to_dict()
    assert np.array_equal(ForestSnapshot.from_dict(d).visit_counts, snap.visit_counts)
    old = {k: v for k, v in d.items() if k != "visit_counts"}  # an older learner's snapshot
    assert np.all(ForestSnapshot.from_dict(old).visit_counts == 1)
    with pytest.raises(ValueError, match="visit_counts"):
        ForestSnapshot.from_dict(_broken(d, "visit_counts", d["visit_counts"][:-1]))


def test_incremental_snapshot_equals_a_fresh_flattening() -> None:
    env = Taxi(seed=9)
    s, _ = env.reset()
    rng = np.random.default_rng(9)
    m = TexploreModel(env.spec, seed=2)
    for k in range(400):
        a = int(rng.integers(6))
        s2, r, term, _, _ = env.step(a)
        m.add(Transition(s, a, r, s2, term))
        s = s2 if not term else env.reset()[0]
        if k % 7 == 0 or k > 380:
            inc = m.snapshot().to_dict()
            m._flat_cache.clear()  # noqa: SLF001 - force a full flattening
            fresh = m.snapshot().to_dict()
            for key, v in fresh.items():
                assert np.array_equal(np.asarray(inc[key]), np.asarray(v)), (k, key)


def test_visit_sums_hold_each_pairs_rewards_and_terminations(model: TexploreModel) -> None:
    snap = model.snapshot()
    raw_s, raw_a = np.array(model._raw["s"]), np.array(model._raw["a"])  # noqa: SLF001
    raw_r = np.array(model._raw["r"])  # noqa: SLF001
    raw_t = np.array(model._raw["terminal"], dtype=float)  # noqa: SLF001
    assert snap.visit_rewards.sum() == pytest.approx(raw_r.sum())
    assert snap.visit_terms.sum() == raw_t.sum()
    for a in range(snap.num_actions):
        lo, hi = snap.visit_start[a], snap.visit_start[a + 1]
        for q in range(lo, min(hi, lo + 5)):
            mine = (raw_a == a) & np.all(raw_s == snap.visit_states[q], axis=1)
            assert snap.visit_rewards[q] == pytest.approx(raw_r[mine].sum())
            assert snap.visit_terms[q] == raw_t[mine].sum()
    d = snap.to_dict()
    back = ForestSnapshot.from_dict(d)
    assert np.array_equal(back.visit_rewards, snap.visit_rewards)
    old = {k: v for k, v in d.items() if k not in ("visit_rewards", "visit_terms")}
    assert np.all(np.isnan(ForestSnapshot.from_dict(old).visit_rewards))
    with pytest.raises(ValueError, match="visit_terms"):
        ForestSnapshot.from_dict(_broken(d, "visit_terms", d["visit_counts"] + 1.0))


@pytest.mark.slow
def test_shrunk_snapshot_equals_the_shrunk_model() -> None:
    env = Taxi(seed=4)
    s, _ = env.reset()
    rng = np.random.default_rng(4)
    m = TexploreModel(env.spec, seed=3, leaf_shrink=2.0)
    plain = TexploreModel(env.spec, seed=3)
    for k in range(300):
        a = int(rng.integers(6))
        s2, r, term, _, _ = env.step(a)
        for model in (m, plain):
            model.add(Transition(s, a, r, s2, term))
        s = s2 if not term else env.reset()[0]
        if k % 50 == 49:  # snapshots along the way: cached trees must follow the changes
            snap = m.snapshot()
            for q, act in _queries(40):
                _assert_same_prediction(m.predict(q, act), inference.predict(snap, q, act))
    # Shrinking spreads probability: the shrunk model gives some outcomes the raw one never
    # predicts at that (state, action), and never removes one.
    wider = 0
    for q, act in _queries(100):
        a_, b_ = m.predict(q, act), plain.predict(q, act)
        for f in range(4):
            assert set(b_.values[f].tolist()) <= set(a_.values[f].tolist())
            wider += a_.values[f].size > b_.values[f].size
    assert wider > 0


def test_leaf_shrink_must_not_be_negative() -> None:
    from services.learner.texplore_agent import TexploreOptions
    from shared.options import parse

    with pytest.raises(ValueError, match="leaf_shrink"):
        TexploreModel(Taxi(seed=1).spec, leaf_shrink=-1.0)
    with pytest.raises(ValueError, match="learner.options.leaf_shrink: -0.5 must be at least"):
        parse(TexploreOptions, {"leaf_shrink": -0.5}, "learner.options", "texplore")
