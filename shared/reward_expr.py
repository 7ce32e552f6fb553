"""A small, safe expression language for an env's known reward and termination.

An expression such as ``where(y[0] >= 0.6, 0, -1)`` reads the state ``x`` (indexed:
``x[0]``), the action index ``a`` and the next state ``y`` (indexed), numbers, ``pi``,
arithmetic (``+ - * / ** %``, unary minus), comparisons (chains too: ``0 < x[0] < 1``),
logic (``and or not`` or ``& | ~``, both meaning element-wise logical operations) and the
functions sin, cos, tan, abs, sqrt, exp, log, minimum, maximum, where and clip.

The text is parsed with :mod:`ast` and every node checked against that whitelist; the
checked tree is turned into nested numpy closures, never handed to ``eval``. Anything else
(attributes, other names or calls, keyword arguments, lambdas, strings, an index outside the
state) is a ValueError naming the offending piece. A compiled expression evaluates M
transitions at once: ``x`` (M, D), ``a`` (M,), ``y`` (M, D) -> (M,) floats.
"""

from __future__ import annotations

import ast
from collections.abc import Callable
from functools import lru_cache
from typing import Any

import numpy as np

# One evaluation step of the compiled tree: (x, a, y) -> an array broadcastable to (M,).
_Eval = Callable[[np.ndarray, np.ndarray, np.ndarray], Any]

# name -> (numpy function, number of arguments)
FUNCTIONS: dict[str, tuple[Callable[..., Any], int]] = {
    "sin": (np.sin, 1), "cos": (np.cos, 1), "tan": (np.tan, 1), "abs": (np.abs, 1),
    "sqrt": (np.sqrt, 1), "exp": (np.exp, 1), "log": (np.log, 1),
    "minimum": (np.minimum, 2), "maximum": (np.maximum, 2),
    "where": (np.where, 3), "clip": (np.clip, 3),
}
CONSTANTS: dict[str, float] = {"pi": float(np.pi)}
STATE_NAMES = ("x", "y")  # indexed: x[i], y[i]
ACTION_NAME = "a"

_BINARY: dict[type[ast.operator], Callable[[Any, Any], Any]] = {
    ast.Add: np.add, ast.Sub: np.subtract, ast.Mult: np.multiply,
    ast.Div: np.true_divide, ast.Pow: np.power, ast.Mod: np.mod,
    # & and | on conditions: logical, so they also work on numbers (nonzero is true)
    ast.BitAnd: np.logical_and, ast.BitOr: np.logical_or,
}
_COMPARE: dict[type[ast.cmpop], Callable[[Any, Any], Any]] = {
    ast.Lt: np.less, ast.LtE: np.less_equal, ast.Gt: np.greater,
    ast.GtE: np.greater_equal, ast.Eq: np.equal, ast.NotEq: np.not_equal,
}
_BOOL: dict[type[ast.boolop], Callable[[Any, Any], Any]] = {
    ast.And: np.logical_and, ast.Or: np.logical_or,
}
_ALLOWED = (f"names {', '.join(STATE_NAMES)} (indexed), {ACTION_NAME}, "
            f"{', '.join(CONSTANTS)}; functions {', '.join(FUNCTIONS)}")


class Expression:
    """A checked expression compiled to numpy; call it on (x, a, y)."""

    def __init__(self, source: str, evaluate: _Eval, max_index: int) -> None:
        self.source = source
        self._evaluate = evaluate
        # The largest state index the expression reads (-1: none), for a dimension check.
        self.max_index = max_index

    def __call__(self, x: Any, a: Any, y: Any) -> np.ndarray:
        xs = np.asarray(x, dtype=np.float64)
        ys = np.asarray(y, dtype=np.float64)
        acts = np.asarray(a)
        if xs.ndim != 2 or ys.shape != xs.shape or acts.shape != (xs.shape[0],):
            raise ValueError(f"expected x (M, D), a (M,), y (M, D); got x {xs.shape}, "
                             f"a {acts.shape}, y {ys.shape}")
        if self.max_index >= xs.shape[1]:
            raise ValueError(f"expression {self.source!r} reads index {self.max_index}, the "
                             f"states have {xs.shape[1]} features")
        # where() evaluates both branches, so a branch may divide by zero where unused.
        with np.errstate(all="ignore"):
            out = np.asarray(self._evaluate(xs, acts, ys), dtype=np.float64)
        return np.broadcast_to(out, (xs.shape[0],)).copy()

    def __repr__(self) -> str:
        return f"Expression({self.source!r})"


def compile_expression(source: str, dim: int | None = None) -> Expression:
    """``source`` checked and compiled; with ``dim``, its indices are checked against a
    ``dim``-feature state too. ValueError naming the offending piece otherwise."""
    expr = _compile(source)
    if dim is not None and expr.max_index >= dim:
        raise ValueError(f"in {source!r}: index {expr.max_index} is outside a state of "
                         f"{dim} features (0..{dim - 1})")
    return expr


@lru_cache(maxsize=256)
def _compile(source: str) -> Expression:
    if not isinstance(source, str) or not source.strip():
        raise ValueError("an expression must be non-empty text")
    try:
        tree = ast.parse(source.strip(), mode="eval")
    except SyntaxError as exc:
        raise ValueError(f"in {source!r}: syntax error: {exc.msg}") from None
    builder = _Builder(source.strip())
    try:
        evaluate = builder.build(tree.body)
    except RecursionError:
        raise ValueError(f"in {source[:60]!r}...: nested too deeply") from None
    return Expression(source, evaluate, builder.max_index)


class _Builder:
    """Walks a parsed expression, refusing what is not whitelisted, into closures."""

    def __init__(self, source: str) -> None:
        self.source = source
        self.max_index = -1

    def _fail(self, node: ast.AST, why: str) -> ValueError:
        piece = ast.get_source_segment(self.source, node) or type(node).__name__
        return ValueError(f"in {self.source!r}: {piece!r}: {why}")

    def build(self, node: ast.AST) -> _Eval:  # noqa: PLR0911, PLR0912 - one case per node kind
        if isinstance(node, ast.Constant):
            return self._constant(node)
        if isinstance(node, ast.Name):
            return self._name(node)
        if isinstance(node, ast.Subscript):
            return self._subscript(node)
        if isinstance(node, ast.UnaryOp):
            return self._unary(node)
        if isinstance(node, ast.BinOp):
            op = _BINARY.get(type(node.op))
            if op is None:
                raise self._fail(node, f"operator {type(node.op).__name__} is not allowed")
            left, right = self.build(node.left), self.build(node.right)
            return lambda x, a, y: op(left(x, a, y), right(x, a, y))
        if isinstance(node, ast.BoolOp):
            join = _BOOL[type(node.op)]
            parts = [self.build(v) for v in node.values]

            def boolean(x: np.ndarray, a: np.ndarray, y: np.ndarray) -> Any:
                out = parts[0](x, a, y)
                for part in parts[1:]:
                    out = join(out, part(x, a, y))
                return out
            return boolean
        if isinstance(node, ast.Compare):
            return self._compare(node)
        if isinstance(node, ast.Call):
            return self._call(node)
        kind = {ast.Attribute: "attribute access", ast.Lambda: "lambda",
                ast.IfExp: "a conditional expression (use where(c, a, b))"}.get(
                    type(node), type(node).__name__)
        raise self._fail(node, f"{kind} is not allowed")

    def _constant(self, node: ast.Constant) -> _Eval:
        value = node.value
        if isinstance(value, bool) or not isinstance(value, int | float):
            raise self._fail(node, "only numbers are allowed as constants")
        number = float(value)
        return lambda x, a, y: number

    def _name(self, node: ast.Name) -> _Eval:
        if node.id == ACTION_NAME:
            return lambda x, a, y: a
        if node.id in CONSTANTS:
            value = CONSTANTS[node.id]
            return lambda x, a, y: value
        if node.id in STATE_NAMES:
            raise self._fail(node, f"{node.id} is a state: index it, e.g. {node.id}[0]")
        raise self._fail(node, f"unknown name (allowed: {_ALLOWED})")

    def _subscript(self, node: ast.Subscript) -> _Eval:
        target = node.value
        if not isinstance(target, ast.Name) or target.id not in STATE_NAMES:
            raise self._fail(node, f"only {' and '.join(STATE_NAMES)} can be indexed")
        index = node.slice
        if not (isinstance(index, ast.Constant) and isinstance(index.value, int)
                and not isinstance(index.value, bool)):
            raise self._fail(node, "the index must be a whole number 0 or more, e.g. x[0]")
        i = index.value
        self.max_index = max(self.max_index, i)
        if target.id == "x":
            return lambda x, a, y: x[:, i]
        return lambda x, a, y: y[:, i]

    def _unary(self, node: ast.UnaryOp) -> _Eval:
        operand = self.build(node.operand)
        if isinstance(node.op, ast.USub):
            return lambda x, a, y: np.negative(operand(x, a, y))
        if isinstance(node.op, ast.UAdd):
            return operand
        # not and ~ both negate a condition
        return lambda x, a, y: np.logical_not(operand(x, a, y))

    def _compare(self, node: ast.Compare) -> _Eval:
        ops = []
        for op in node.ops:
            fn = _COMPARE.get(type(op))
            if fn is None:
                raise self._fail(node, f"comparison {type(op).__name__} is not allowed")
            ops.append(fn)
        terms = [self.build(node.left)] + [self.build(c) for c in node.comparators]

        def compare(x: np.ndarray, a: np.ndarray, y: np.ndarray) -> Any:
            values = [t(x, a, y) for t in terms]
            out = ops[0](values[0], values[1])
            for k in range(1, len(ops)):  # a < b < c is a < b and b < c
                out = np.logical_and(out, ops[k](values[k], values[k + 1]))
            return out
        return compare

    def _call(self, node: ast.Call) -> _Eval:
        if not isinstance(node.func, ast.Name):
            raise self._fail(node.func, "only the whitelisted functions can be called "
                                        f"({', '.join(FUNCTIONS)})")
        name = node.func.id
        if name not in FUNCTIONS:
            raise self._fail(node.func, f"unknown function (allowed: {', '.join(FUNCTIONS)})")
        if node.keywords:
            raise self._fail(node, "keyword arguments are not allowed")
        fn, arity = FUNCTIONS[name]
        if len(node.args) != arity or any(isinstance(v, ast.Starred) for v in node.args):
            raise self._fail(node, f"{name} takes {arity} argument{'s' * (arity > 1)}, "
                                   f"got {len(node.args)}")
        args = [self.build(v) for v in node.args]
        return lambda x, a, y: fn(*(arg(x, a, y) for arg in args))
