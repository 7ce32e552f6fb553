"""The reward expression language: what it computes on arrays, what it refuses and how it
says so, and the EnvSpec field that carries it over the bus."""

from __future__ import annotations

import math

import numpy as np
import pytest

from services.env.sdk import DescriptionError, RewardModel, describe
from shared.bus import parse_message
from shared.codec import encode
from shared.description import EnvSpec, FeatureSpec
from shared.messages import Description
from shared.reward_expr import compile_expression

X = np.array([[0.5, -1.0], [0.7, 2.0], [-0.2, 0.0]])
A = np.array([0, 1, 2])
Y = np.array([[0.6, 0.0], [0.1, 3.0], [-1.0, 0.5]])


def run(source: str) -> list[float]:
    return compile_expression(source, dim=2)(X, A, Y).tolist()


def test_arithmetic_names_and_functions_by_hand() -> None:
    assert run("x[0] + 2 * y[1] - a") == pytest.approx([0.5, 5.7, -1.2])
    assert run("x[1] ** 2 / 4 % 0.75") == [0.25, 0.25, 0.0]
    assert run("-x[0]") == [-0.5, -0.7, 0.2]
    assert run("where(y[0] >= 0.6, 0, -1)") == [0.0, -1.0, -1.0]
    assert run("abs(y[0]) + minimum(x[0], y[0]) + maximum(a, 1)") == \
        pytest.approx([2.1, 1.2, 2.0])
    assert run("clip(x[1], -0.5, 1)") == [-0.5, 1.0, 0.0]
    assert run("sin(pi / 2) + cos(0) + tan(0) + sqrt(4) + exp(0) + log(1)") == [5.0] * 3
    assert run("7") == [7.0] * 3  # a constant is spread over the batch


def test_comparisons_and_logic() -> None:
    assert run("y[0] >= 0.6") == [1.0, 0.0, 0.0]
    assert run("0 < x[0] < 0.6") == [1.0, 0.0, 0.0]  # a chain is a conjunction
    assert run("(x[0] > 0) & (a == 1)") == [0.0, 1.0, 0.0]
    assert run("(x[0] > 0.6) | (a == 2)") == [0.0, 1.0, 1.0]
    assert run("x[0] > 0 and a != 0") == [0.0, 1.0, 0.0]
    assert run("x[0] < 0 or a == 0") == [1.0, 0.0, 1.0]
    assert run("not (x[0] > 0)") == [0.0, 0.0, 1.0]
    assert run("~(x[0] > 0)") == [0.0, 0.0, 1.0]
    assert run("where(abs(x[0]) > pi / 2, -1, 0)") == [0.0, 0.0, 0.0]


def test_where_may_divide_by_zero_in_the_branch_it_does_not_take() -> None:
    assert run("where(x[1] == 0, 0, 1 / x[1])") == [-1.0, 0.5, 0.0]


@pytest.mark.parametrize(("source", "message"), [
    ("__import__('os')", r"'__import__': unknown function"),
    ("x.shape", r"'x.shape': attribute access is not allowed"),
    ("x[0].real", r"attribute access is not allowed"),
    ("lambda: 1", r"lambda is not allowed"),
    ("z + 1", r"'z': unknown name \(allowed: names x, y \(indexed\), a, pi"),
    ("open(1)", r"'open': unknown function"),
    ("x", r"'x': x is a state: index it"),
    ("a[0]", r"'a\[0\]': only x and y can be indexed"),
    ("x[-1]", r"'x\[-1\]': the index must be a whole number 0 or more"),
    ("x[0:2]", r"the index must be a whole number"),
    ("x[a]", r"the index must be a whole number"),
    ("'text'", r"only numbers are allowed"),
    ("True", r"only numbers are allowed"),
    ("1 if a else 0", r"conditional expression \(use where"),
    ("sin(x[0], 1)", r"sin takes 1 argument, got 2"),
    ("where(x[0] > 0, 1)", r"where takes 3 arguments, got 2"),
    ("clip(x[0], a_min=0, a_max=1)", r"keyword arguments are not allowed"),
    ("x[0] // 2", r"operator FloorDiv is not allowed"),
    ("a in x", r"comparison In is not allowed"),
    ("[x[0]]", r"List is not allowed"),
    ("x[0] +", r"syntax error"),
    ("x[0]; 1", r"syntax error"),
    ("", r"non-empty"),
])
def test_refused_with_the_offending_piece_named(source: str, message: str) -> None:
    with pytest.raises(ValueError, match=message):
        compile_expression(source)


def test_an_index_outside_the_state_is_refused_once_the_dimension_is_known() -> None:
    compile_expression("y[3] > 0")  # no dimension yet: fine
    with pytest.raises(ValueError, match=r"index 3 is outside a state of 2 features"):
        compile_expression("y[3] > 0", dim=2)
    with pytest.raises(ValueError, match=r"reads index 3, the states have 2 features"):
        compile_expression("y[3] > 0")(X, A, Y)


def test_shapes_are_checked_at_evaluation() -> None:
    with pytest.raises(ValueError, match=r"expected x \(M, D\), a \(M,\), y \(M, D\)"):
        compile_expression("x[0]")(X, A[:2], Y)


def spec(**kw: object) -> EnvSpec:
    return EnvSpec(name="line", num_actions=3,
                   features=(FeatureSpec(name="p", min=-1.2, max=0.6, discrete=False),
                             FeatureSpec(name="v", min=-1, max=1, discrete=False)),
                   reward_min=-1, reward_max=0, **kw)  # type: ignore[arg-type]


def test_reward_model_evaluates_reward_and_termination() -> None:
    model = RewardModel(reward="where(y[0] >= 0.6, 0, -1)", terminal="y[0] >= 0.6")
    reward, terminal = model.evaluate(X, A, Y)
    assert reward.tolist() == [0.0, -1.0, -1.0] and terminal.tolist() == [1.0, 0.0, 0.0]
    never = RewardModel(reward="-1")  # a continuing task never ends
    assert never.evaluate(X, A, Y)[1].tolist() == [0.0, 0.0, 0.0]
    assert RewardModel(reward="0", terminal="2 * x[0]").evaluate(X, A, Y)[1].tolist() == \
        [1.0, 1.0, 0.0]  # a probability is kept in [0, 1]


def test_env_spec_checks_its_reward_model_against_its_dimension() -> None:
    assert spec(reward_model=RewardModel(reward="-1", terminal="y[1] > 0")).reward_model
    with pytest.raises(ValueError, match=r"reward_model.terminal: in 'y\[2\] > 0': index 2 "
                                         r"is outside a state of 2 features"):
        spec(reward_model=RewardModel(reward="-1", terminal="y[2] > 0"))
    with pytest.raises(ValueError, match=r"reward_model.reward: in 'x\[0\] \+ q': 'q': "
                                         r"unknown name"):
        spec(reward_model={"reward": "x[0] + q"})


def test_reward_model_round_trips_through_the_description_message() -> None:
    known = spec(reward_model=RewardModel(reward="where(y[0] >= 0.6, 0, -1)",
                                          terminal="y[0] >= 0.6"))
    back = parse_message(encode(Description(run="r", env_id="env0", spec=known).model_dump()),
                         Description, "r")
    assert back.spec == known and back.spec.reward_model == known.reward_model
    assert back.spec.reward_model is not None
    assert back.spec.reward_model.evaluate(X, A, Y)[0].tolist() == [0.0, -1.0, -1.0]


def corridor(**kw: object) -> EnvSpec:
    return describe("corridor", actions=["left", "right"], features={"cell": (0, 4)},
                    reward=(-1, 10), stochastic=False, **kw)  # type: ignore[arg-type]


def test_describe_takes_a_reward_model_as_an_object_or_a_dict() -> None:
    model = RewardModel(reward="where(y[0] == 4, 10, -1)", terminal="y[0] == 4")
    assert corridor(reward_model=model).reward_model == model
    assert corridor(reward_model={"reward": model.reward, "terminal": model.terminal}
                    ).reward_model == model
    assert corridor().reward_model is None


def test_describe_names_a_wrong_reward_model() -> None:
    with pytest.raises(DescriptionError, match=r"describe\('corridor'\): reward_model."
                                               r"terminal: in 'y\[1\] == 4': index 1 is "
                                               r"outside a state of 1 features"):
        corridor(reward_model={"reward": "-1", "terminal": "y[1] == 4"})
    with pytest.raises(DescriptionError, match=r"describe\('corridor'\): reward_model.reward:"
                                               r" in 'x\.y': 'x\.y': attribute access"):
        corridor(reward_model={"reward": "x.y"})
    with pytest.raises(DescriptionError, match=r"describe\('corridor'\): reward_model.reward: "
                                               r"Field required"):
        corridor(reward_model={"terminal": "y[0] == 4"})
    with pytest.raises(DescriptionError, match=r"reward_model.rewards: Extra inputs"):
        corridor(reward_model={"reward": "-1", "rewards": "0"})


def test_math_constant() -> None:
    assert compile_expression("pi")(X, A, Y)[0] == math.pi
