"""shared/grid.py: node order, multilinear weights, budgets from an env spec, the wire form."""

from __future__ import annotations

import numpy as np
import pytest

from shared.codec import decode, encode
from shared.description import EnvSpec, FeatureSpec
from shared.grid import Grid


def awkward() -> Grid:
    # Bounds and spacings that are not exact in binary, as Mountain Car's are.
    return Grid([-1.2, -0.07, 0.0], [0.6, 0.07, 3.0], [7, 9, 4])


def test_nodes_are_in_c_order_and_index_unravel_invert_each_other() -> None:
    g = Grid([0.0, 10.0], [1.0, 12.0], [2, 3])
    assert g.nodes().tolist() == [[0.0, 10.0], [0.0, 11.0], [0.0, 12.0],
                                  [1.0, 10.0], [1.0, 11.0], [1.0, 12.0]]
    assert g.index([1, 2]) == 5 and g.index([0, 1]) == 1
    assert g.unravel(4).tolist() == [1, 1]
    flat = np.arange(g.size)
    assert np.array_equal(g.index(g.unravel(flat)), flat)
    with pytest.raises(ValueError, match="outside"):
        g.index([2, 0])


def test_weights_sum_to_one_and_are_not_negative_inside_and_outside_the_box() -> None:
    g = awkward()
    x = np.random.default_rng(3).uniform([-2, -0.2, -1], [1, 0.2, 4], size=(500, 3))
    idx, w = g.corners(x)
    assert idx.shape == w.shape == (500, 8) and idx.dtype == np.int64
    assert np.allclose(w.sum(axis=1), 1.0, rtol=0, atol=1e-12)
    assert w.min() >= 0.0 and idx.min() >= 0 and idx.max() < g.size


def test_corners_of_a_point_in_a_cell_are_its_c_ordered_nodes_with_hand_weights() -> None:
    g = Grid([0.0, 0.0], [2.0, 4.0], [3, 3])  # nodes at 0, 1, 2 and 0, 2, 4
    idx, w = g.corners([1.25, 1.0])  # cell (1, 0); fractions 0.25 and 0.5
    assert idx.tolist() == [[3, 4, 6, 7]]
    assert np.allclose(w, [[0.75 * 0.5, 0.75 * 0.5, 0.25 * 0.5, 0.25 * 0.5]])


def test_values_at_the_nodes_come_back_exactly() -> None:
    g = awkward()
    values = np.random.default_rng(0).normal(size=(g.size, 2))
    assert np.array_equal(g.interpolate(values, g.nodes()), values)
    _, w = g.corners(g.nodes())
    assert np.array_equal(np.sort(w, axis=1)[:, -1], np.ones(g.size))


def test_linear_and_multilinear_functions_are_interpolated_exactly() -> None:
    g = awkward()
    nodes = g.nodes()
    x = np.random.default_rng(1).uniform(g.lows, g.highs, size=(200, 3))
    linear = nodes @ np.array([2.0, -30.0, 0.5]) + 4.0
    assert np.allclose(g.interpolate(linear, x), x @ np.array([2.0, -30.0, 0.5]) + 4.0,
                       rtol=0, atol=1e-12)
    product = nodes[:, 0] * nodes[:, 1] * nodes[:, 2]  # multilinear: exact too
    assert np.allclose(g.interpolate(product, x), x[:, 0] * x[:, 1] * x[:, 2],
                       rtol=0, atol=1e-12)
    # Between nodes a curved function is not exact: x0**2 at 0.5 on nodes 0, 1 reads 0.5.
    line = Grid([0.0], [1.0], [2])
    assert line.interpolate(line.nodes()[:, 0] ** 2, [[0.5]])[0] == pytest.approx(0.5)


def test_points_outside_the_box_read_the_value_at_the_nearest_surface_point() -> None:
    g = Grid([0.0, 0.0], [1.0, 2.0], [3, 5])
    values = g.nodes() @ np.array([1.0, 10.0])
    out = np.array([[-5.0, 1.3], [0.4, 9.0], [7.0, -1.0]])
    inside = np.array([[0.0, 1.3], [0.4, 2.0], [1.0, 0.0]])
    assert np.allclose(g.interpolate(values, out), inside @ np.array([1.0, 10.0]))
    assert np.array_equal(g.corners(out)[0], g.corners(inside)[0])


def test_interpolate_keeps_the_trailing_shape_of_the_values() -> None:
    g = Grid([0.0], [1.0], [2])
    values = np.array([[[0.0, 1.0], [2.0, 3.0]], [[4.0, 5.0], [6.0, 7.0]]])  # (2, 2, 2)
    assert g.interpolate(values, [[0.25]]).tolist() == [[[1.0, 2.0], [3.0, 4.0]]]


def test_a_constant_dimension_has_one_node_and_is_ignored() -> None:
    g = Grid([0.0, 5.0], [1.0, 5.0], [2, 1])
    assert g.size == 2 and g.nodes().tolist() == [[0.0, 5.0], [1.0, 5.0]]
    assert g.interpolate(np.array([1.0, 3.0]), [[0.5, 7.0]])[0] == pytest.approx(2.0)
    with pytest.raises(ValueError, match="single point"):
        Grid([0.0], [0.0], [2])


def test_bad_points_are_refused() -> None:
    g = Grid([0.0, 0.0], [1.0, 1.0], [2, 2])
    with pytest.raises(ValueError, match="shape"):
        g.corners(np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        g.corners([[0.5, np.nan]])
    with pytest.raises(ValueError, match="values have shape"):
        g.interpolate(np.zeros(3), [[0.5, 0.5]])


def spec(*features: FeatureSpec) -> EnvSpec:
    return EnvSpec(name="box", num_actions=2, features=features, reward_min=-1, reward_max=0)


def test_for_spec_gives_discrete_features_a_node_per_value_and_shares_the_rest() -> None:
    s = spec(FeatureSpec(name="gear", min=0, max=3),
             FeatureSpec(name="x", min=-1.0, max=1.0, discrete=False),
             FeatureSpec(name="v", min=-2.0, max=2.0, discrete=False))
    g = Grid.for_spec(s, max_nodes=1000)  # 4 gears leave 250: 15 * 15 = 225 <= 250 < 16 * 16
    assert g.counts.tolist() == [4, 15, 15] and g.size == 900
    assert g.lows.tolist() == [0.0, -1.0, -2.0] and g.highs.tolist() == [3.0, 1.0, 2.0]
    assert Grid.for_spec(s, max_nodes=400).counts.tolist() == [4, 10, 10]  # exact square
    assert 0.0 not in Grid.for_spec(s, max_nodes=400).axes()[1]
    # Centred: 100 fits 10 * 10, but the count is odd: 9, a node at each range's middle.
    centred = Grid.for_spec(s, max_nodes=400, centred=True)
    assert centred.counts.tolist() == [4, 9, 9] and centred.axes()[1][4] == 0.0
    assert Grid.for_spec(s, max_nodes=35, centred=True).counts.tolist() == [4, 2, 2]
    assert Grid.for_spec(s, max_nodes=36, centred=True).counts.tolist() == [4, 3, 3]
    assert Grid.for_spec(s, max_nodes=16).counts.tolist() == [4, 2, 2]
    with pytest.raises(ValueError, match="at least 16 nodes"):
        Grid.for_spec(s, max_nodes=15)


def test_for_spec_with_only_continuous_or_only_discrete_features() -> None:
    cont = spec(*(FeatureSpec(name=f"x{i}", min=0, max=1, discrete=False) for i in range(4)))
    assert Grid.for_spec(cont, max_nodes=20**4 - 1).counts.tolist() == [19] * 4
    assert Grid.for_spec(cont, max_nodes=20**4).counts.tolist() == [20] * 4
    assert Grid.for_spec(cont, max_nodes=21**4 - 1, centred=True).counts.tolist() == [19] * 4
    assert Grid.for_spec(cont, max_nodes=21**4, centred=True).counts.tolist() == [21] * 4
    # Not centred: even counts, no node at a range's middle.
    assert Grid.for_spec(cont, max_nodes=21**4, centred=False).counts.tolist() == [20] * 4
    assert Grid.for_spec(cont, max_nodes=11**4, centred=False).counts.tolist() == [10] * 4
    # A discrete feature's nodes are the integers inside its bounds.
    disc = spec(FeatureSpec(name="n", min=0.5, max=3.2), FeatureSpec(name="m", min=0, max=1))
    g = Grid.for_spec(disc, max_nodes=6)
    assert g.counts.tolist() == [3, 2] and g.lows.tolist() == [1.0, 0.0]
    with pytest.raises(ValueError, match="alone need 6 nodes"):
        Grid.for_spec(disc, max_nodes=5)
    with pytest.raises(ValueError, match="no integer"):
        Grid.for_spec(spec(FeatureSpec(name="k", min=0.2, max=0.8)), max_nodes=10)


def test_to_dict_round_trips_through_the_wire_codec() -> None:
    g = awkward()
    d = g.to_dict()
    assert d == {"lows": [-1.2, -0.07, 0.0], "highs": [0.6, 0.07, 3.0], "counts": [7, 9, 4]}
    back = Grid.from_dict(decode(encode(d)))
    assert back == g and np.array_equal(back.nodes(), g.nodes())
    assert Grid.from_dict({k: np.asarray(v) for k, v in d.items()}) == g


@pytest.mark.parametrize(("data", "message"), [
    ({"lows": [0.0], "highs": [1.0]}, "missing counts"),
    ({"lows": [0.0], "highs": [1.0], "counts": [2], "step": 1}, "unexpected fields step"),
    ({"lows": [0.0], "highs": [1.0], "counts": [2.5]}, "counts must be a list of integers"),
    ({"lows": [0.0], "highs": [1.0], "counts": [True]}, "counts must be a list of integers"),
    ({"lows": [0.0], "highs": [1.0], "counts": [1]}, r"counts\[0\] must be at least 2"),
    ({"lows": [0.0], "highs": [1.0], "counts": [0]}, "counts must be at least 1"),
    ({"lows": [0.0, 0.0], "highs": [1.0], "counts": [2]}, "lengths 2, 1 and 1"),
    ({"lows": [float("nan")], "highs": [1.0], "counts": [2]}, "lows must be finite"),
    ({"lows": [2.0], "highs": [1.0], "counts": [2]}, r"lows\[0\] = 2.0 > highs\[0\]"),
    ({"lows": "0", "highs": [1.0], "counts": [2]}, "lows must be a list"),
    ({"lows": [["a"]], "highs": [1.0], "counts": [2]}, "lows must be a list of numbers"),
    ({"lows": [[0.0]], "highs": [1.0], "counts": [2]}, "lows must be a non-empty flat list"),
    ({"lows": [], "highs": [], "counts": []}, "lows must be a non-empty flat list"),
    ({"lows": [0.0] * 2, "highs": [1.0] * 2, "counts": [10**4] * 2}, "more than"),
    ([1, 2], "mapping"),
])
def test_from_dict_names_the_bad_field(data: object, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        Grid.from_dict(data)  # type: ignore[arg-type]
