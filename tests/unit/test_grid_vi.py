"""services/planner/grid_vi.py: the interpolated, uncertainty-blended backup, by hand."""

from __future__ import annotations

import numpy as np
import pytest

from services.planner.grid_vi import GridBackup, greedy_q_at, solve_grid
from shared.grid import Grid

GAMMA = 0.9


def chain(n: int = 5) -> tuple[Grid, np.ndarray, np.ndarray, np.ndarray]:
    """Nodes 0..n-1 on a line. Action 0 moves right one node, action 1 stays; reward -1
    except at the last node, where the episode ends with 0."""
    grid = Grid([0.0], [float(n - 1)], [n])
    x = grid.nodes()[:, 0]
    succ = np.stack([np.minimum(x + 1.0, n - 1), x], axis=1)[:, :, None]
    reward = np.full((n, 2), -1.0)
    reward[-1] = 0.0
    terminal = np.zeros((n, 2))
    terminal[-1] = 1.0
    return grid, succ, reward, terminal


def test_a_chain_solves_to_the_hand_computed_discounted_costs() -> None:
    grid, succ, reward, terminal = chain()
    sol = solve_grid(grid, succ, reward, terminal, np.zeros((5, 2)), GAMMA, v_max=0.0)
    # Right: V(3) = -1, V(2) = -1 - 0.9, V(1) = -1 - 0.9 * 1.9, V(0) = -1 - 0.9 * 2.71.
    right = [-3.439, -2.71, -1.9, -1.0, 0.0]
    stay = [-1.0 + GAMMA * v for v in right[:4]] + [0.0]
    assert np.allclose(sol.q[:, 0], right, atol=1e-9)
    assert np.allclose(sol.q[:, 1], stay, atol=1e-9)
    assert sol.residual < 1e-6 and sol.sweeps >= 2 and sol.seconds >= 0.0


def test_wholly_uncertain_pairs_are_worth_v_max_everywhere() -> None:
    grid, succ, reward, terminal = chain()
    sol = solve_grid(grid, succ, reward, terminal, np.ones((5, 2)), GAMMA, v_max=10.0,
                     q0=np.zeros((5, 2)))
    assert np.array_equal(sol.q, np.full((5, 2), 10.0))
    assert sol.sweeps == 2 and sol.residual == 0.0  # set in one sweep, unchanged in the next


def test_half_uncertainty_blends_the_model_with_v_max() -> None:
    # Node 0 (reward -1) leads to node 1 (reward 0), which stays; c = 0.5 at both.
    # Q1 = 0.5 (0 + 0.9 Q1) + 0.5 * 10  ->  Q1 = 5 / 0.55
    # Q0 = 0.5 (-1 + 0.9 Q1) + 0.5 * 10
    grid = Grid([0.0], [1.0], [2])
    succ = np.array([[[1.0]], [[1.0]]])
    reward = np.array([[-1.0], [0.0]])
    sol = solve_grid(grid, succ, reward, np.zeros((2, 1)), np.full((2, 1), 0.5), GAMMA,
                     v_max=10.0, tol=1e-12)
    q1 = 5.0 / 0.55
    assert sol.q[1, 0] == pytest.approx(q1, abs=1e-9)
    assert sol.q[0, 0] == pytest.approx(0.5 * (-1.0 + GAMMA * q1) + 5.0, abs=1e-9)
    # Certain at node 1: Q1 = 0 and Q0 = 0.5 * (-1 + 0) + 5.
    sol = solve_grid(grid, succ, reward, np.zeros((2, 1)), np.array([[0.5], [0.0]]), GAMMA,
                     v_max=10.0, tol=1e-12)
    assert sol.q[:, 0] == pytest.approx([4.5, 0.0], abs=1e-9)


def test_the_chance_the_episode_ends_discounts_the_future() -> None:
    # A self-loop with reward -1 that ends half the time: Q = -1 + 0.9 * 0.5 * Q.
    grid = Grid([0.0], [1.0], [2])
    succ = np.zeros((2, 1, 1))
    sol = solve_grid(grid, succ, np.full((2, 1), -1.0), np.full((2, 1), 0.5),
                     np.zeros((2, 1)), GAMMA, v_max=0.0, tol=1e-12)
    assert sol.q[0, 0] == pytest.approx(-1.0 / (1.0 - 0.45), abs=1e-9)


def test_a_warm_start_converges_in_fewer_sweeps() -> None:
    grid, succ, reward, terminal = chain(60)
    unc = np.zeros((60, 2))
    cold = solve_grid(grid, succ, reward, terminal, unc, 0.95, v_max=0.0, tol=1e-8)
    reward2 = reward.copy()
    reward2[:, 1] = -1.1  # staying costs a little more: the optimal values do not move
    warm = solve_grid(grid, succ, reward2, terminal, unc, 0.95, v_max=0.0, tol=1e-8,
                      q0=cold.q)
    again = solve_grid(grid, succ, reward2, terminal, unc, 0.95, v_max=0.0, tol=1e-8)
    assert np.allclose(warm.q, again.q, atol=1e-6)
    assert warm.sweeps < again.sweeps
    assert warm.sweeps <= 3


def test_a_successor_between_nodes_reads_each_actions_blended_values_then_the_best() -> None:
    # 2 x 2 nodes over [0, 1]^2: 0 (0,0), 1 (0,1), 2 (1,0), 3 (1,1). Nodes 1-3 end the
    # episode with action-dependent rewards; both actions at node 0 lead to (0.25, 0.5),
    # whose corner weights are 0.375, 0.375, 0.125, 0.125.
    grid = Grid([0.0, 0.0], [1.0, 1.0], [2, 2])
    reward = np.array([[0.0, -0.1], [1.0, 0.0], [0.0, 2.0], [4.0, 0.0]])
    terminal = np.array([[0.0, 0.0], [1.0, 1.0], [1.0, 1.0], [1.0, 1.0]])
    succ = np.zeros((4, 2, 2))
    succ[0] = [0.25, 0.5]
    sol = solve_grid(grid, succ, reward, terminal, np.zeros((4, 2)), GAMMA, v_max=5.0,
                     tol=1e-12)
    # Action 0 blended: B0 = 0.375 Q00 + 0.375 * 1 + 0.125 * 4; action 1: 0.375 Q01 + 0.25.
    # B0 is the larger, so B0 = 0.375 * 0.9 B0 + 0.875.
    b0 = 0.875 / (1.0 - 0.375 * GAMMA)
    assert sol.q[0, 0] == pytest.approx(GAMMA * b0, abs=1e-9)
    assert sol.q[0, 1] == pytest.approx(-0.1 + GAMMA * b0, abs=1e-9)
    assert sol.q[1:].tolist() == reward[1:].tolist()
    # The best of the blends, not the blend of the bests (that would give 0.375 V0 + 1.125).
    v0 = 1.125 / (1.0 - 0.375 * GAMMA)
    assert abs(sol.q[0, 0] - GAMMA * v0) > 0.1


def test_greedy_q_at_reads_interpolated_rows() -> None:
    grid = Grid([0.0], [2.0], [3])
    q = np.array([[0.0, 1.0], [2.0, 1.0], [4.0, 7.0]])
    assert greedy_q_at(grid, q, np.array([1.0])).tolist() == [2.0, 1.0]
    assert greedy_q_at(grid, q, np.array([[0.5], [1.5], [9.0]])).tolist() == [
        [1.0, 1.0], [3.0, 4.0], [4.0, 7.0]]


def test_single_sweeps_on_a_prepared_backup_reach_the_full_solve() -> None:
    grid, succ, reward, terminal = chain(8)
    unc = np.zeros((8, 2))
    backup = GridBackup(grid, succ, reward, terminal, unc, GAMMA, v_max=0.0)
    q = backup.initial()
    for _ in range(50):
        backup.sweep(q, max_sweeps=1)
    full = solve_grid(grid, succ, reward, terminal, unc, GAMMA, v_max=0.0, tol=1e-12)
    assert np.allclose(q, full.q, atol=1e-9)


@pytest.mark.parametrize(("change", "message"), [
    ({"gamma": 1.0}, "gamma"),
    ({"reward": np.zeros((4, 2))}, "reward has shape"),
    ({"terminal": np.full((5, 2), 1.5)}, r"terminal must be in \[0, 1\]"),
    ({"uncertainty": np.full((5, 2), -0.1)}, r"uncertainty must be in \[0, 1\]"),
    ({"uncertainty": np.zeros((5, 3))}, "uncertainty has shape"),
    ({"next_states": np.zeros((5, 2, 2))}, "next_states has shape"),
    ({"reward": np.full((5, 2), np.nan)}, "reward contains NaN"),
    ({"q0": np.zeros((5, 1))}, "q0 has shape"),
])
def test_bad_arrays_are_refused_with_their_name(change: dict[str, object], message: str) -> None:
    grid, succ, reward, terminal = chain()
    args: dict[str, object] = {"next_states": succ, "reward": reward, "terminal": terminal,
                               "uncertainty": np.zeros((5, 2)), "gamma": GAMMA, "v_max": 0.0}
    args.update(change)
    with pytest.raises(ValueError, match=message):
        solve_grid(grid, **args)  # type: ignore[arg-type]


def drift(quarter: float = 0.25, c: float = 0.0) -> tuple[Grid, np.ndarray, np.ndarray,
                                                         np.ndarray, np.ndarray]:
    """Nodes 0..4 on a line; action 0 moves right by ``quarter`` of a node spacing a step,
    action 1 does nothing; -1 a step everywhere, uncertainty ``c`` everywhere."""
    grid = Grid([0.0], [4.0], [5])
    x = grid.nodes()[:, 0]
    succ = np.stack([np.minimum(x + quarter, 4.0), x], axis=1)[:, :, None]
    reward = np.full((5, 2), -1.0)
    return grid, succ, reward, np.zeros((5, 2)), np.full((5, 2), c)


def test_holding_follows_the_model_until_one_node_spacing_is_crossed() -> None:
    grid, succ, reward, terminal, unc = drift()
    backup = GridBackup(grid, succ, reward, terminal, unc, GAMMA, v_max=0.0, hold=10)
    # Four quarter steps reach the next node exactly: the rewards of those four steps,
    # then gamma^4 of the value there.
    assert backup.steps[0, 0] == 4
    assert backup.const[0, 0] == pytest.approx(-(1 + GAMMA + GAMMA**2 + GAMMA**3))
    assert backup.coef[0, 0] == pytest.approx(GAMMA**4)
    base, frac = grid.cells(np.array([[1.0]]))
    assert backup.succ_base[0, 0] == base[0] and backup.succ_frac[0, 0, 0] == frac[0, 0]
    # Doing nothing is a fixed point: one step, the one-step backup's own self-loop.
    assert backup.steps[0, 1] == 1
    assert backup.const[0, 1] == -1.0 and backup.coef[0, 1] == pytest.approx(GAMMA)
    # Against the wall at 4 the move is clipped away: one step.
    assert backup.steps[4, 0] == 1


def test_hold_caps_the_steps_and_one_is_the_one_step_backup() -> None:
    grid, succ, reward, terminal, unc = drift()
    two = GridBackup(grid, succ, reward, terminal, unc, GAMMA, v_max=0.0, hold=2)
    assert two.steps[0, 0] == 2 and two.coef[0, 0] == pytest.approx(GAMMA**2)
    assert two.succ_frac[0, 0, 0] == pytest.approx(0.5)
    one = GridBackup(grid, succ, reward, terminal, unc, GAMMA, v_max=0.0, hold=1)
    assert one.steps.max() == 1 and one.succ_frac[0, 0, 0] == pytest.approx(0.25)
    for bad in (0, -3, 1.5, True):
        with pytest.raises(ValueError, match="hold"):
            GridBackup(grid, succ, reward, terminal, unc, GAMMA, v_max=0.0, hold=bad)


def test_held_steps_fold_the_uncertainty_blend_at_every_step() -> None:
    # c = 0.5 everywhere, V_MAX 10: each step adds carry * (0.5 * -1 + 0.5 * 10) and
    # multiplies the carry by 0.5 * gamma.
    grid, succ, reward, terminal, unc = drift(c=0.5)
    backup = GridBackup(grid, succ, reward, terminal, unc, GAMMA, v_max=10.0, hold=10)
    ratio = 0.5 * GAMMA
    assert backup.const[0, 0] == pytest.approx(4.5 * sum(ratio**k for k in range(4)))
    assert backup.coef[0, 0] == pytest.approx(ratio**4)


def test_held_backups_solve_a_slow_drift_exactly_at_the_nodes() -> None:
    # Right moves a quarter spacing a step toward the wall at 4, rewarded -x (linear, so
    # the interpolated rewards between nodes are exact); at the wall it stays, worth
    # -4 / (1 - gamma). From node i the exact value sums the 4 (4 - i) steps before the
    # wall. A one-step backup blurs it: the interpolation lets value leak back from each
    # cell's far node.
    grid = Grid([0.0], [4.0], [5])
    x = grid.nodes()[:, 0]
    succ = (x + 0.25)[:, None, None]  # the grid clips the wall node's move (and the path's)
    reward = -x[:, None]
    unc = np.zeros((5, 1))
    wall = -4.0 / (1 - GAMMA)
    exact = [sum(GAMMA**k * -(i + k / 4) for k in range(4 * (4 - i)))
             + GAMMA ** (4 * (4 - i)) * wall for i in range(5)]
    held = solve_grid(grid, succ, reward, np.zeros((5, 1)), unc, GAMMA, 0.0, tol=1e-12,
                      hold=8)
    assert np.allclose(held.q[:, 0], exact, atol=1e-8)
    one = solve_grid(grid, succ, reward, np.zeros((5, 1)), unc, GAMMA, 0.0, tol=1e-12)
    assert abs(one.q[0, 0] - exact[0]) > 0.1
