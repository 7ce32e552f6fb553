"""The states the planner plans from: one root per env, so one planner serves a fleet.

Each env's observations arrive in their own order (their own ``seq``); the root of an env is
its newest observation, with the actions taken before it (for a model over action
histories) and the newest step that reached that env (a budgeted plan waits until the model
has learned it). Episodes of different envs interleave, so a core that works per episode
(a model drawn per episode, exploration scored by episode returns) sees one global episode
number per (env, episode).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from services.planner.action_history import ActionHistory
from services.planner.taken_pairs import TakenPairs
from shared.messages import Observation


@dataclass
class Root:
    """One env's newest observation and what a plan from it waits for."""

    env_id: str
    obs: Observation
    history: tuple[int, ...]
    since: float  # when this observation became the root
    transition: int  # newest seq of this env reached by a step (not a reset), as of it
    planned_seq: int = -1  # the root last planned from
    planned_covered: bool = False  # whether that plan had the step into it learned
    seen_seq: int = -1  # the root the core last planned from (root_changed)

    @property
    def live(self) -> bool:
        return not (self.obs.terminated or self.obs.truncated)


@dataclass
class _EnvTrack:
    history: ActionHistory
    taken: TakenPairs = field(default_factory=TakenPairs)
    transition_seq: int = -1
    reward_seq: int = -1


class Roots:
    def __init__(self, history_len: int) -> None:
        self.history_len = history_len
        self.by_env: dict[str, Root] = {}
        self._tracks: dict[str, _EnvTrack] = {}
        self._episodes: dict[tuple[str, int], int] = {}
        self._turn = 0

    def episode(self, env_id: str, episode: int) -> int:
        """The global episode number of an env's episode (0, 1, ... in order first seen)."""
        key = (env_id, episode)
        if key not in self._episodes:
            self._episodes[key] = len(self._episodes)
        return self._episodes[key]

    def observe(self, obs: Observation, now: float
                ) -> tuple[tuple[np.ndarray, int] | None, tuple[int, float] | None]:
        """Feed one observation; returns the real (state, action) pair that led to it and
        its (global episode, reward), each None when there is none (or it came before)."""
        track = self._tracks.get(obs.env_id)
        if track is None:
            track = self._tracks[obs.env_id] = _EnvTrack(ActionHistory(self.history_len))
        pair = track.taken.observe(obs)
        reward = None
        if obs.seq > track.reward_seq:
            track.reward_seq = obs.seq
            reward = (self.episode(obs.env_id, obs.episode), obs.reward)
        if obs.last_action is not None:
            track.transition_seq = max(track.transition_seq, obs.seq)
        root = self.by_env.get(obs.env_id)
        if root is None or obs.seq >= root.obs.seq:
            history = track.history.observe(obs)
            if root is None:
                self.by_env[obs.env_id] = Root(obs.env_id, obs, history, now,
                                               track.transition_seq)
            else:
                if obs.seq != root.obs.seq:
                    root.since = now
                root.obs, root.history, root.transition = obs, history, track.transition_seq
        return pair, reward

    def live(self) -> list[Root]:
        return [r for r in self.by_env.values() if r.live]

    def next_in_turn(self) -> Root | None:
        """Real time: the live roots in turn, one per planning step."""
        live = self.live()
        if not live:
            return None
        self._turn = (self._turn + 1) % len(live)
        return live[self._turn]

    def due(self, learned: dict[str, int], learned_any: int, cover_wait_s: float,
            now: float) -> tuple[Root, bool] | None:
        """Budgeted: the root to plan from now, and whether the model has learned the step
        into it. Each root once, on a model that has learned that step (``learned`` by env;
        ``learned_any`` for a learner that reports no env); after ``cover_wait_s`` without
        it, on the model there is; again if that plan went ahead without the step and it
        came. The root that has waited longest goes first."""
        best: tuple[Root, bool] | None = None
        for root in self.live():
            covered = learned.get(root.env_id, learned_any if not learned else -1) \
                >= root.transition
            if root.obs.seq == root.planned_seq:
                due = covered and not root.planned_covered
            else:
                due = covered or now - root.since >= cover_wait_s
            if due and (best is None or root.since < best[0].since):
                best = (root, covered)
        if best is not None:
            best[0].planned_seq, best[0].planned_covered = best[0].obs.seq, best[1]
        return best
