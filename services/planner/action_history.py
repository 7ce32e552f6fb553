"""The last k actions taken before each observation, as the planner's root needs them.

With an action delay the next state depends on actions already chosen but not yet executed,
so TEXPLORE's model and planner take the last k actions as part of the state (``history``).
The learner rebuilds them from the experience stream; the planner rebuilds them from the
observations it plans from (each carries the action that led to it), most recent first, the
same order the model and the in-process loop use. An episode starts with none (-1, "no
action": a delayed env executes no-ops until the first chosen action arrives).
"""

from __future__ import annotations

from shared.messages import Observation


class ActionHistory:
    """Feed every observation in arrival order; ``observe`` returns the root's history."""

    def __init__(self, k: int) -> None:
        if k < 0:
            raise ValueError(f"history must be >= 0, got {k}")
        self.k = k
        self._recent: list[int] = []
        self._episode = -1
        self._step = -1

    def observe(self, obs: Observation) -> tuple[int, ...]:
        if self.k == 0:
            return ()
        same_episode = obs.episode == self._episode
        if obs.step == 0 or not same_episode:
            # A new episode (or one joined late: its earlier actions are unknown).
            self._recent = [] if obs.step == 0 or obs.last_action is None else [obs.last_action]
        elif obs.step == self._step + 1 and obs.last_action is not None:
            self._recent = [obs.last_action, *self._recent][: self.k]
        elif obs.step != self._step:
            # Observations were missed: only the newest action is known.
            self._recent = [] if obs.last_action is None else [obs.last_action]
        self._episode, self._step = obs.episode, obs.step
        return tuple(self._recent)
