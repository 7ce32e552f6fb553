"""Tile coder and bins over EnvSpec ranges."""

from __future__ import annotations

import numpy as np
import pytest

from services.learner.tile_coding import Binner, TileCoder
from shared.description import EnvSpec, FeatureSpec

CONT = EnvSpec(
    name="cont", num_actions=3,
    features=(FeatureSpec(name="p", min=-1.2, max=0.6, discrete=False),
              FeatureSpec(name="v", min=-0.07, max=0.07, discrete=False)),
    reward_min=-1, reward_max=0,
)
MIXED = EnvSpec(
    name="mixed", num_actions=2,
    features=(FeatureSpec(name="room", min=0, max=3),
              FeatureSpec(name="x", min=0.0, max=1.0, discrete=False)),
    reward_min=-1, reward_max=0,
)
GRID = EnvSpec(
    name="grid", num_actions=4,
    features=(FeatureSpec(name="r", min=0, max=4), FeatureSpec(name="c", min=0, max=4)),
    reward_min=-1, reward_max=0,
)


def test_one_tile_per_tiling_dense_and_in_range() -> None:
    coder = TileCoder(CONT, tilings=8, tiles=10)
    assert not coder.hashed and coder.num_features == 8 * 11 * 11
    rng = np.random.default_rng(0)
    x = rng.uniform(CONT.lows, CONT.highs, size=(500, 2))
    idx = coder.active(x)
    assert idx.shape == (500, 8)
    assert idx.min() >= 0 and idx.max() < coder.num_features
    # Dense layout: tiling k owns the k-th block of indices.
    assert np.array_equal(idx // (11 * 11), np.broadcast_to(np.arange(8), idx.shape))
    assert np.array_equal(coder.active(x[0]), idx[0])  # one state -> (tilings,)
    # The range's corners and points beyond it (clipped) are still valid.
    edge = coder.active(np.array([CONT.lows, CONT.highs, CONT.highs + 1.0]))
    assert edge.max() < coder.num_features


def test_generalisation_falls_off_with_distance() -> None:
    coder = TileCoder(CONT, tilings=10, tiles=10)
    a = np.array([-0.3, 0.0])
    width = 1.8 / 10  # one tile of position
    shared = [len(set(coder.active(a)) & set(coder.active(a + [d, 0.0])))
              for d in (0.0, 0.02 * width, 0.5 * width, 2 * width)]
    assert shared[0] == 10
    assert shared[0] >= shared[1] >= shared[2] >= shared[3]
    assert shared[1] >= 8 and 3 <= shared[2] <= 7 and shared[3] == 0


def test_discrete_features_pass_through() -> None:
    coder = TileCoder(GRID, tilings=10)
    assert coder.tilings == 1  # every feature passes through: identical tilings collapse
    states = np.array([[r, c] for r in range(5) for c in range(5)], dtype=float)
    idx = coder.active(states)[:, 0]
    assert len(set(idx.tolist())) == 25 and coder.num_features == 25
    mixed = TileCoder(MIXED, tilings=4, tiles=5)
    # Rooms never share a tile, whatever x is.
    r0 = mixed.active(np.array([0.0, 0.5]))
    r1 = mixed.active(np.array([1.0, 0.5]))
    assert not set(r0) & set(r1)
    assert mixed.coords(np.array([2.0, 0.5]))[0, :, 0].tolist() == [2, 2, 2, 2]


def test_hashing_is_deterministic_and_keeps_equal_tiles_equal() -> None:
    dense = TileCoder(CONT, tilings=10, tiles=10)
    hashed = TileCoder(CONT, tilings=10, tiles=10, hash_size=4096)
    again = TileCoder(CONT, tilings=10, tiles=10, hash_size=4096)
    assert hashed.hashed and hashed.num_features == 4096
    rng = np.random.default_rng(1)
    x = rng.uniform(CONT.lows, CONT.highs, size=(200, 2))
    h, d = hashed.active(x), dense.active(x)
    assert np.array_equal(h, again.active(x))
    assert h.min() >= 0 and h.max() < 4096
    # Same dense tile -> same hashed tile; distinct tiles rarely collide.
    same = d[:, None, :] == d[None, :, :]
    hh = np.broadcast_to(h[:, None, :], same.shape), np.broadcast_to(h[None, :, :], same.shape)
    assert np.array_equal(hh[0][same], hh[1][same])
    assert len(np.unique(h)) >= 0.9 * len(np.unique(d))


def test_bad_arguments() -> None:
    with pytest.raises(ValueError):
        TileCoder(CONT, tilings=0)
    with pytest.raises(ValueError):
        TileCoder(CONT, tiles=[4, 4, 4])
    with pytest.raises(ValueError):
        TileCoder(CONT).active(np.zeros((3, 3)))


def test_binner() -> None:
    b = Binner(MIXED, nstates=4)
    keys = b.key(np.array([[2.0, 0.0], [2.0, 0.26], [2.0, 1.0], [3.0, 0.99]]))
    assert keys.tolist() == [[2.0, 0.0], [2.0, 1.0], [2.0, 3.0], [3.0, 3.0]]
    assert Binner(GRID, None).identity
    with pytest.raises(ValueError):
        Binner(CONT, None)
