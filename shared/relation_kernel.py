"""An env's declared relations (shared/structure.py ObjectView) compiled to flat arrays and
evaluated in jitted code: what a planner needs to give the trees the relation inputs of a
state it simulates (TEXPLORE's ``relations`` option), where :class:`shared.relations.Relations`
evaluates them with numpy on given states.

A relation holds when one of its alternatives holds; an alternative holds when each of its
pairs of terms is equal. ``same`` is one alternative (left attribute i equal to right
attribute i); ``member`` one alternative per point (left attribute i equal to the point's
coordinate i); a ``member`` without points has none and is always false. A term is a
constant, a state feature, or a feature looked up in a table, NaN (nowhere) when the
feature is off the table or the entry is None; NaN equals nothing, as in ``Relations``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from shared.kernels import kernel
from shared.structure import ObjectView, RelationSpec, Term


class RelationArrays(NamedTuple):
    """Relations as arrays: relation r's alternatives are ``alt_start[r]:alt_start[r + 1]``,
    alternative k's pairs ``pair_start[k]:pair_start[k + 1]``, pair p compares terms
    ``pair_left[p]`` and ``pair_right[p]``. Term t is the constant ``term_value[t]`` when
    ``term_feature[t]`` < 0, else that feature, looked up in
    ``tables[table_start[t]:table_start[t] + table_len[t]]`` when ``table_start[t]`` >= 0."""

    alt_start: np.ndarray  # (relations + 1,) int64
    pair_start: np.ndarray  # (alternatives + 1,) int64
    pair_left: np.ndarray  # (pairs,) int64
    pair_right: np.ndarray  # (pairs,) int64
    term_feature: np.ndarray  # (terms,) int64, -1: a constant
    term_value: np.ndarray  # (terms,) float64
    table_start: np.ndarray  # (terms,) int64, -1: no table
    table_len: np.ndarray  # (terms,) int64
    tables: np.ndarray  # (entries,) float64, NaN: nowhere

    @property
    def size(self) -> int:
        """How many relations."""
        return int(self.alt_start.size - 1)

    @classmethod
    def empty(cls) -> RelationArrays:
        """No relations (typed as any other, so jitted code compiles once for both)."""
        i, f = np.empty(0, np.int64), np.empty(0, np.float64)
        return cls(np.zeros(1, np.int64), np.zeros(1, np.int64), i, i, i, f, i, i, f)


class _Builder:
    """Collects terms (each distinct one once) and tables while relations are compiled."""

    def __init__(self, view: ObjectView) -> None:
        self.attrs: dict[str, Term] = {f"{o.name}.{attr}": t for o in view.objects
                                       for attr, t in o.attributes.items()}
        self.terms: dict[tuple[int, float, int], int] = {}
        self.feature: list[int] = []
        self.value: list[float] = []
        self.table_start: list[int] = []
        self.table_len: list[int] = []
        self.tables: list[float] = []
        self.known_tables: dict[tuple[float | None, ...], int] = {}

    def _add(self, feature: int, value: float, table: tuple[float | None, ...] | None) -> int:
        start = -1
        if table is not None:
            start = self.known_tables.get(table, -1)
            if start < 0:
                start = self.known_tables[table] = len(self.tables)
                self.tables += [np.nan if v is None else float(v) for v in table]
        key = (feature, value, start)
        if key not in self.terms:
            self.terms[key] = len(self.feature)
            self.feature.append(feature)
            self.value.append(value)
            self.table_start.append(start)
            self.table_len.append(0 if table is None else len(table))
        return self.terms[key]

    def ref(self, ref: str | float) -> int:
        """The term of an attribute named ``object.attribute``, or of a number."""
        if not isinstance(ref, str):
            return self._add(-1, float(ref), None)
        term = self.attrs[ref]
        if term.feature is None:
            return self._add(-1, float(term.value), None)  # type: ignore[arg-type]
        return self._add(term.feature, 0.0, term.table)


def compile_relations(view: ObjectView) -> RelationArrays:
    """``view``'s relations, in its order, as :class:`RelationArrays`."""
    b = _Builder(view)
    alt_start, pair_start = [0], [0]
    left_terms: list[int] = []
    right_terms: list[int] = []

    def alternative(rel: RelationSpec, right: tuple[str | float, ...]) -> None:
        for lhs, rhs in zip(rel.left, right, strict=True):
            left_terms.append(b.ref(lhs))
            right_terms.append(b.ref(rhs))
        pair_start.append(len(left_terms))

    for rel in view.relations:
        if rel.kind == "same":
            alternative(rel, rel.right)
        else:
            for point in rel.points:
                alternative(rel, tuple(float(v) for v in point))
        alt_start.append(len(pair_start) - 1)
    i64 = np.int64
    return RelationArrays(
        np.array(alt_start, i64), np.array(pair_start, i64), np.array(left_terms, i64),
        np.array(right_terms, i64), np.array(b.feature, i64), np.array(b.value, np.float64),
        np.array(b.table_start, i64), np.array(b.table_len, i64),
        np.array(b.tables, np.float64))


@kernel(inline="always")
def _term(rel, t, state):
    f = rel.term_feature[t]
    if f < 0:
        return rel.term_value[t]
    x = state[f]
    start = rel.table_start[t]
    if start < 0:
        return x
    idx = np.rint(x)
    if idx != x or idx < 0 or idx >= rel.table_len[t]:
        return np.nan
    return rel.tables[start + int(idx)]


@kernel
def relation_bits(rel, state, out):
    """Each relation's truth in ``state`` as 1.0 or 0.0, into ``out`` (one per relation)."""
    alt_start, pair_start = rel.alt_start, rel.pair_start
    pair_left, pair_right = rel.pair_left, rel.pair_right
    for r in range(alt_start.size - 1):
        holds = False
        for k in range(alt_start[r], alt_start[r + 1]):
            every = True
            for p in range(pair_start[k], pair_start[k + 1]):
                # NaN (an object nowhere) is equal to nothing
                if not _term(rel, pair_left[p], state) == _term(rel, pair_right[p], state):
                    every = False
                    break
            if every:
                holds = True
                break
        out[r] = 1.0 if holds else 0.0


def relation_inputs(rel: RelationArrays, state: np.ndarray) -> np.ndarray:
    """The relations of one state as a float 0/1 vector."""
    out = np.empty(rel.size)
    relation_bits(rel, np.asarray(state, dtype=np.float64), out)
    return out


def relations_for(view: ObjectView | None, count: int) -> RelationArrays | None:
    """What a planner needs to build the inputs of a model whose trees take ``count``
    relation inputs, compiled from the env's ``view`` (its description's objects); None when
    the model takes none. ValueError when the env declares none, or another number."""
    if count == 0:
        return None
    if view is None:
        raise ValueError(f"the model's trees take {count} relation inputs "
                         "(learner.options.relations) but the env declares no objects")
    compiled = compile_relations(view)
    if compiled.size != count:
        raise ValueError(f"the model's trees take {count} relation inputs, the env declares "
                         f"{compiled.size} relations")
    return compiled
