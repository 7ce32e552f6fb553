"""A regular grid's nodes as a Gaussian process's test points: the coordinates, and the axes
they combine, so that a covariance that factors over the inputs is built per axis."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from services.learner.gp.kernels import FloatArray


@dataclass(frozen=True, eq=False)
class GridPoints:
    """Every combination of the axes' values in C order (the last axis fastest), the order
    of ``shared.grid.Grid.nodes()``."""

    axes: tuple[FloatArray, ...]
    values: FloatArray  # (N, D), one row per node

    @classmethod
    def from_axes(cls, axes: Sequence[FloatArray]) -> GridPoints:
        columns = [np.asarray(a, dtype=np.float64) for a in axes]
        if not columns or any(c.ndim != 1 or len(c) == 0 for c in columns):
            raise ValueError("a grid needs at least one axis, each a non-empty 1-D array")
        mesh = np.meshgrid(*columns, indexing="ij")
        return cls(tuple(columns), np.stack([m.ravel() for m in mesh], axis=1))

    def __len__(self) -> int:
        return len(self.values)

    @property
    def dim(self) -> int:
        return len(self.axes)

    def leading_span(self, start: int, stop: int) -> tuple[int, int, int]:
        """The leading axis's values [first, last) whose rows cover rows [start, stop), and
        the row where the first of them begins."""
        stride = len(self) // len(self.axes[0])
        first, last = start // stride, -(-stop // stride)
        return first, last, first * stride
