"""The TEXPLORE model's raw experiences (s, a, r, s2, terminal, last actions) as growing
numpy columns: about 80 bytes an experience on Taxi, where a list of per-experience
arrays and floats took over 400 (most of the learner's growth but the trees')."""

from __future__ import annotations

import numpy as np

FIELDS = ("s", "a", "r", "s2", "terminal", "h")


class ExperienceColumns:
    """``cols[name]`` is the column of the experiences so far (a view: rows in arrival
    order); :meth:`append` adds one experience, doubling the capacity when full."""

    def __init__(self, dim: int, history: int, capacity: int = 256) -> None:
        self._n = 0
        self._cols: dict[str, np.ndarray] = {
            "s": np.zeros((capacity, dim)), "a": np.zeros(capacity, np.int64),
            "r": np.zeros(capacity), "s2": np.zeros((capacity, dim)),
            "terminal": np.zeros(capacity, np.bool_),
            "h": np.zeros((capacity, history), np.int64)}

    def __len__(self) -> int:
        return self._n

    def __getitem__(self, name: str) -> np.ndarray:
        return self._cols[name][: self._n]

    def append(self, s: np.ndarray, a: int, r: float, s2: np.ndarray, terminal: bool,
               h: np.ndarray) -> None:
        i = self._n
        if i == self._cols["a"].shape[0]:
            self._cols = {k: np.concatenate([c, np.zeros_like(c)]) for k, c in self._cols.items()}
        for name, value in zip(FIELDS, (s, a, r, s2, terminal, h), strict=True):
            self._cols[name][i] = value
        self._n += 1
