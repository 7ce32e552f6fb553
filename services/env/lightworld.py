"""Light World (Konidaris & Barto 2007, as used for TEXPLORE-VANIR), a continuing task.

Four rooms visited in a cycle 0 -> 1 -> 2 -> 3 -> 0. Each room is a rectangle of h x w cells
(5..8 each way, walls included) whose border cells are walls, except its lock and its door,
two cells in the border the agent can step onto from the neighbouring inside cell. A key
lies on a random inside cell, drawn anew each time the agent enters the room.

State (17 features, all integer): row, col (row 0 the room's south wall), have_key,
door_open, room, then 12 light sensors, key / lock / door x N / E / W / S. A sensor reads
10 - d when its object lies that way, d the distance along that sensor's axis (N counts
rows north, E columns east, ...), else 0; an object in the agent's row reads 10 on both N
and S, one in its column 10 on both E and W. The key's lights go out once it is held and
the door lights up only once open (Konidaris & Barto's lit door); the lock always shines.
The sensors locate each lit object exactly, so the state is Markov.

Actions N, E, W, S, pickup, press. Pickup on the key's cell takes the key; press on the lock
with the key opens the door; a move outwards from the open door's cell leaves the room for
the next one, +10, arriving on that room's entry cell with no key and its door closed.
Everything else gives 0. Stochastic: a move goes as intended with 0.9, else to one of the
two perpendicular directions (0.05 each); pickup and press always act. The task never
terminates (episodic = False).

The papers leave the geometry open; this one (sizes, lock, door and entry cells) is
chosen for the module, every room has a key (the reference has one keyless room), and the
start is a uniform inside cell of room 0.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from services.env.base import BuiltinEnv
from services.env.grid import Cell, compass_deltas, perpendiculars, slip
from shared.description import EnvSpec, FeatureSpec

NORTH, EAST, WEST, SOUTH, PICKUP, PRESS = range(6)
ACTION_NAMES = ("north", "east", "west", "south", "pickup", "press")
DELTA = compass_deltas(north=NORTH, south=SOUTH, east=EAST, west=WEST)
PERPENDICULAR = perpendiculars(north=NORTH, south=SOUTH, east=EAST, west=WEST)
SLIP_PROB = 0.1
MAX_SENSE = 10
LEAVE_REWARD = 10.0
OBJECTS = ("key", "lock", "door")
SENSOR_DIRS = ("n", "e", "w", "s")
FEATURE_NAMES = ("row", "col", "have_key", "door_open", "room") + tuple(
    f"{obj}_{d}" for obj in OBJECTS for d in SENSOR_DIRS)


@dataclass(frozen=True)
class Room:
    height: int  # rows, walls included
    width: int  # columns, walls included
    lock: Cell  # a border cell
    door: Cell  # a border cell
    entry: Cell  # the inside cell an arriving agent stands on

    def inside(self, row: int, col: int) -> bool:
        return 0 < row < self.height - 1 and 0 < col < self.width - 1

    def exit_direction(self) -> int:
        """The move that leaves through the door (outwards from its wall)."""
        r, c = self.door
        if r == self.height - 1:
            return NORTH
        if r == 0:
            return SOUTH
        return EAST if c == self.width - 1 else WEST


ROOMS: tuple[Room, ...] = (
    Room(height=8, width=7, lock=(2, 6), door=(5, 6), entry=(1, 3)),  # exits east
    Room(height=6, width=5, lock=(0, 3), door=(0, 1), entry=(2, 1)),  # exits south
    Room(height=8, width=5, lock=(3, 4), door=(3, 0), entry=(6, 2)),  # exits west
    Room(height=6, width=7, lock=(0, 4), door=(5, 2), entry=(3, 5)),  # exits north
)
MAX_SIDE = max(max(r.height, r.width) for r in ROOMS)


def sensors(row: int, col: int, obj: Cell | None) -> list[int]:
    """[N, E, W, S] light readings of an object at ``obj`` (None: unlit)."""
    if obj is None:
        return [0, 0, 0, 0]
    orow, ocol = obj
    return [
        MAX_SENSE - (orow - row) if orow >= row else 0,
        MAX_SENSE - (ocol - col) if ocol >= col else 0,
        MAX_SENSE - (col - ocol) if ocol <= col else 0,
        MAX_SENSE - (row - orow) if orow <= row else 0,
    ]


class LightWorld(BuiltinEnv):
    """Light World; see the module docstring."""

    def __init__(self, stochastic: bool = True, seed: int | None = None) -> None:
        self.stochastic = bool(stochastic)
        bounds = {"row": MAX_SIDE - 1, "col": MAX_SIDE - 1, "have_key": 1, "door_open": 1,
                  "room": len(ROOMS) - 1}
        spec = EnvSpec(
            name="lightworld",
            num_actions=6,
            action_names=ACTION_NAMES,
            features=tuple(FeatureSpec(name=n, min=0, max=bounds.get(n, MAX_SENSE))
                           for n in FEATURE_NAMES),
            reward_min=0.0,
            reward_max=LEAVE_REWARD,
            stochastic=self.stochastic,
            episodic=False,
        )
        super().__init__(spec, seed)
        self._room = 0
        self._row = self._col = 1
        self._key: Cell = (1, 1)
        self._have_key = self._door_open = False

    @property
    def key_cell(self) -> Cell:
        return self._key

    def _obs(self) -> np.ndarray:
        room = ROOMS[self._room]
        r, c = self._row, self._col
        values = [r, c, int(self._have_key), int(self._door_open), self._room]
        values += sensors(r, c, None if self._have_key else self._key)
        values += sensors(r, c, room.lock)
        values += sensors(r, c, room.door if self._door_open else None)
        return np.array(values, dtype=np.float64)

    def _place_key(self) -> None:
        room = ROOMS[self._room]
        self._key = (int(self._rng.integers(1, room.height - 1)),
                     int(self._rng.integers(1, room.width - 1)))

    def set_state(self, room: int, row: int, col: int, key: Cell,
                  have_key: bool = False, door_open: bool = False) -> None:
        """Place the agent and the key directly (for tests and model checks)."""
        spec_room = ROOMS[room]
        on_border_cell = (row, col) in (spec_room.lock, spec_room.door)
        if not (spec_room.inside(row, col) or on_border_cell):
            raise ValueError(f"({row}, {col}) is a wall of room {room}")
        if not spec_room.inside(*key):
            raise ValueError(f"key {key} must be on an inside cell of room {room}")
        self._room, self._row, self._col, self._key = room, row, col, key
        self._have_key, self._door_open = bool(have_key), bool(door_open)
        self._begin_episode()

    def reset(self, seed: int | None = None) -> tuple[np.ndarray, dict[str, Any]]:
        self._reseed(seed)
        room = ROOMS[0]
        self._room = 0
        self._row = int(self._rng.integers(1, room.height - 1))
        self._col = int(self._rng.integers(1, room.width - 1))
        self._have_key = self._door_open = False
        self._place_key()
        self._begin_episode()
        return self._obs(), {}

    def _can_enter(self, row: int, col: int) -> bool:
        room = ROOMS[self._room]
        return room.inside(row, col) or (row, col) in (room.lock, room.door)

    def step(self, action: int) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        a = self._checked_action(action)
        room = ROOMS[self._room]
        here = (self._row, self._col)
        reward = 0.0
        if a == PICKUP:
            if here == self._key and not self._have_key:
                self._have_key = True
        elif a == PRESS:
            if here == room.lock and self._have_key:
                self._door_open = True
        else:
            direction = a
            if self.stochastic:
                direction = slip(self._rng, a, PERPENDICULAR[a], SLIP_PROB)
            if self._door_open and here == room.door and direction == room.exit_direction():
                self._room = (self._room + 1) % len(ROOMS)
                self._row, self._col = ROOMS[self._room].entry
                self._have_key = self._door_open = False
                self._place_key()
                reward = LEAVE_REWARD
            else:
                dr, dc = DELTA[direction]
                # Only inside cells connect to one another; a lock or door cell is reached
                # from, and left to, its one inside neighbour.
                r2, c2 = self._row + dr, self._col + dc
                if self._can_enter(r2, c2) and (room.inside(r2, c2) or room.inside(*here)):
                    self._row, self._col = r2, c2
        return self._obs(), reward, False, False, {}
