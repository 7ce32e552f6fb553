"""R-Max counts and the TabularModel snapshot format."""

from __future__ import annotations

import numpy as np
import pytest

from services.env.taxi import Taxi
from services.learner.rmax import RMaxModel
from shared.codec import decode, encode
from shared.description import EnvSpec, FeatureSpec
from shared.snapshots.tabular import TabularModel
from shared.transition import Transition

SPEC = EnvSpec(
    name="toy",
    num_actions=2,
    features=(FeatureSpec(name="x", min=0, max=9), FeatureSpec(name="y", min=0, max=9)),
    reward_min=-1,
    reward_max=1,
)


def st(x: float, y: float = 0.0) -> np.ndarray:
    return np.array([x, y], dtype=np.float64)


def tr(s: float, a: int, r: float, s2: float, terminal: bool = False) -> Transition:
    return Transition(st(s), a, r, st(s2), terminal)


def test_known_after_m_visits_then_frozen() -> None:
    model = RMaxModel(SPEC, known_count=3)
    assert [model.add(tr(0, 1, 1.0, 1)) for _ in range(3)] == [False, False, True]
    snap = model.snapshot()
    i = snap.index_of(st(0))
    assert i is not None and snap.known[i, 1] and not snap.known[i, 0]
    # Frozen: later visits change nothing and report no change.
    assert model.add(tr(0, 1, -1.0, 2)) is False
    snap2 = model.snapshot()
    assert snap2.reward[i, 1] == 1.0
    assert snap2.trans_prob.tolist() == [1.0]
    assert model.num_experiences == 4
    assert model.num_known == 1


def test_empirical_probabilities_and_terminal_accounting() -> None:
    model = RMaxModel(SPEC, known_count=5)
    outcomes = [(1.0, 1, False), (0.0, 1, False), (1.0, 2, False), (-1.0, 7, True),
                (1.0, 1, False)]
    changed = [model.add(tr(0, 0, r, s2, term)) for r, s2, term in outcomes]
    assert changed == [False] * 4 + [True]
    snap = model.snapshot()
    s0, s1, s2 = (snap.index_of(st(x)) for x in (0, 1, 2))
    assert None not in (s0, s1, s2)
    # The terminal transition's next state is not a successor, nor a model state.
    assert snap.index_of(st(7)) is None
    assert snap.num_states == 3 and snap.dim == 2 and snap.num_actions == 2
    assert snap.reward[s0, 0] == pytest.approx(2.0 / 5)
    assert snap.terminal[s0, 0] == pytest.approx(0.2)
    probs = {int(d): p for d, p in zip(snap.trans_dst, snap.trans_prob, strict=True)}
    assert probs == {s1: pytest.approx(0.6), s2: pytest.approx(0.2)}
    assert set(snap.trans_src.tolist()) == {s0} and set(snap.trans_action.tolist()) == {0}
    # Unknown pairs carry nothing.
    assert not snap.known[s1].any() and snap.reward[s1].tolist() == [0.0, 0.0]


def test_counts_are_per_pair() -> None:
    model = RMaxModel(SPEC, known_count=2)
    assert not model.add(tr(0, 0, 0, 1))
    assert not model.add(tr(0, 1, 0, 1))
    assert not model.add(tr(1, 0, 0, 1))
    assert model.add(tr(0, 0, 0, 1))
    snap = model.snapshot()
    assert int(snap.known.sum()) == 1


def test_snapshot_is_a_copy() -> None:
    model = RMaxModel(SPEC, known_count=1)
    model.add(tr(0, 0, 0, 1))
    snap = model.snapshot()
    model.add(tr(1, 0, 0, 2))
    assert snap.num_states == 2 and int(snap.known.sum()) == 1
    assert model.snapshot().num_states == 3


def test_index_of_folds_negative_zero() -> None:
    model = RMaxModel(SPEC, known_count=1)
    model.add(Transition(st(0.0, -0.0), 0, 0.0, st(1), False))
    model.add(Transition(st(-0.0, 0.0), 0, 0.0, st(1), False))
    snap = model.snapshot()
    assert snap.num_states == 2
    assert snap.index_of([0.0, 0.0]) == snap.index_of(np.array([-0.0, -0.0]))


def test_add_rejects_bad_input() -> None:
    model = RMaxModel(SPEC)
    with pytest.raises(ValueError):
        model.add(Transition(st(0), 2, 0.0, st(1), False))
    with pytest.raises(ValueError):
        model.add(Transition(np.zeros(3), 0, 0.0, st(1), False))
    with pytest.raises(ValueError):
        model.add(Transition(st(0), 0, float("nan"), st(1), False))
    with pytest.raises(ValueError):
        RMaxModel(SPEC, known_count=0)


def taxi_model(steps: int = 3000, m: int = 2, seed: int = 0) -> tuple[RMaxModel, list[Transition]]:
    env = Taxi(seed=seed)
    rng = np.random.default_rng(seed)
    model = RMaxModel(env.spec, known_count=m)
    s, _ = env.reset()
    log = []
    for _ in range(steps):
        a = int(rng.integers(6))
        s2, r, term, _, _ = env.step(a)
        t = Transition(s, a, r, s2, term)
        log.append(t)
        model.add(t)
        s = env.reset()[0] if term else s2
    return model, log


def test_taxi_snapshot_is_consistent() -> None:
    model, _ = taxi_model()
    snap = model.snapshot()
    assert snap.known.sum() == model.num_known > 100
    mass = np.zeros(snap.known.shape)
    np.add.at(mass, (snap.trans_src, snap.trans_action), snap.trans_prob)
    assert np.allclose((mass + snap.terminal)[snap.known], 1.0)
    assert np.all(mass[~snap.known] == 0)
    TabularModel.from_dict(snap.to_dict())  # passes its own validation


def test_round_trip_through_dict_and_codec() -> None:
    model, _ = taxi_model()
    snap = model.snapshot()
    back = TabularModel.from_dict(decode(encode(snap.to_dict())))
    for name in ("states", "known", "reward", "terminal", "trans_src", "trans_action",
                 "trans_dst", "trans_prob"):
        a, b = getattr(snap, name), getattr(back, name)
        assert a.dtype == b.dtype and np.array_equal(a, b), name
    row = snap.states[17]
    assert back.index_of(row) == 17


def test_empty_snapshot_round_trip() -> None:
    snap = RMaxModel(SPEC).snapshot()
    assert snap.num_states == 0
    back = TabularModel.from_dict(decode(encode(snap.to_dict())))
    assert back.states.shape == (0, 2) and back.known.shape == (0, 2)
    assert back.index_of(st(0)) is None


def _good() -> dict:
    model = RMaxModel(SPEC, known_count=2)
    model.add(tr(0, 0, 1.0, 1))
    model.add(tr(0, 0, 1.0, 2))
    model.add(tr(1, 1, 0.0, 1, terminal=True))
    model.add(tr(1, 1, 0.0, 0))
    d = model.snapshot().to_dict()
    TabularModel.from_dict(d)
    return d


def _mutations() -> list[tuple[str, object]]:
    def without(key: str):
        return lambda d: d.pop(key)

    def setitem(key: str, fn):
        return lambda d: d.__setitem__(key, fn(d[key]))

    def prob_bump(p):
        p = p.copy()
        p[0] += 0.1
        return p

    def over_one(p):
        p = p.copy()
        p[0] = 1.5
        return p

    return [
        ("missing", without("trans_prob")),
        ("unexpected", lambda d: d.__setitem__("extra", np.zeros(1))),
        ("dtype", setitem("trans_dst", lambda a: a.astype(np.int32))),
        ("dtype", setitem("known", lambda a: a.astype(np.float64))),
        ("numpy array", setitem("reward", lambda a: a.tolist())),
        ("shape", setitem("reward", lambda a: a[:, :1].copy())),
        ("features", setitem("dim", lambda v: 3)),
        ("entries", setitem("trans_prob", lambda a: a[:-1].copy())),
        ("trans_dst out of range", setitem("trans_dst", lambda a: a + 10)),
        ("trans_src out of range", setitem("trans_src", lambda a: a - 5)),
        ("trans_action out of range", setitem("trans_action", lambda a: a + 2)),
        ("sum", setitem("trans_prob", prob_bump)),
        ("[0, 1]", setitem("trans_prob", over_one)),
        ("[0, 1]", setitem("terminal", lambda a: a - 0.5)),
        ("NaN", setitem("reward", lambda a: a * np.nan)),
        ("not known", setitem("known", lambda a: np.zeros_like(a))),
        ("duplicate", setitem("states", lambda a: np.zeros_like(a))),
        ("positive integer", setitem("num_actions", lambda v: 0)),
    ]


@pytest.mark.parametrize(("reason", "mutate"), _mutations())
def test_from_dict_rejects_bad_data(reason: str, mutate) -> None:
    d = _good()
    mutate(d)
    with pytest.raises(ValueError, match=reason.replace("[", r"\[").replace("]", r"\]")):
        TabularModel.from_dict(d)


def test_from_dict_rejects_repeated_successor() -> None:
    d = _good()
    for key in ("trans_src", "trans_action", "trans_dst"):
        d[key] = np.concatenate([d[key][:1], d[key][:1], d[key][2:]])
    d["trans_prob"] = np.concatenate([d["trans_prob"][:1] / 2] * 2 + [d["trans_prob"][2:]])
    with pytest.raises(ValueError, match="twice"):
        TabularModel.from_dict(d)


def test_checkpoint_round_trip() -> None:
    model, log = taxi_model(steps=2000, m=3, seed=1)
    saved = decode(encode(model.state_dict()))  # must survive the codec as plain data
    other = RMaxModel(Taxi().spec, known_count=3)
    other.load_state_dict(saved)
    a, b = model.snapshot(), other.snapshot()
    assert other.num_experiences == model.num_experiences
    assert np.array_equal(a.states, b.states) and np.array_equal(a.known, b.known)
    assert np.array_equal(a.reward, b.reward) and np.array_equal(a.terminal, b.terminal)
    key = lambda s: sorted(zip(s.trans_src.tolist(), s.trans_action.tolist(),  # noqa: E731
                               s.trans_dst.tolist(), s.trans_prob.tolist(), strict=True))
    assert key(a) == key(b)
    # Pending counts survived too: both models react identically to more data.
    _, more = taxi_model(steps=2000, m=3, seed=2)
    assert [model.add(t) for t in more] == [other.add(t) for t in more]
    assert key(model.snapshot()) == key(other.snapshot())


def test_load_state_dict_rejects_mismatch() -> None:
    model, _ = taxi_model(steps=500, m=3)
    d = model.state_dict()
    with pytest.raises(ValueError, match="known_count"):
        RMaxModel(Taxi().spec, known_count=5).load_state_dict(d)
    with pytest.raises(ValueError, match="keys"):
        RMaxModel(Taxi().spec, known_count=3).load_state_dict({k: d[k] for k in list(d)[1:]})
    bad = dict(d)
    bad["count"] = d["count"] + 1
    target = RMaxModel(Taxi().spec, known_count=3)
    target.add(Transition(np.zeros(4), 0, -1.0, np.zeros(4), False))
    with pytest.raises(ValueError):
        target.load_state_dict(bad)
    assert target.num_experiences == 1  # unchanged after a refused load
