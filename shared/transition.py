"""One step of experience, the unit every learner consumes."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class Transition(NamedTuple):
    s: np.ndarray
    a: int
    r: float
    s2: np.ndarray
    terminal: bool  # a true end of the task; a step-cap truncation is never terminal
    truncated: bool = False  # the episode was cut here (step cap): it ends, but not the task
