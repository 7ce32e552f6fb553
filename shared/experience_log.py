"""An append-only log of experience records, by seq: the actor's log of every experience it
published, and the learner's checkpoint of every experience it learned.

Recent records stay in memory (bounded, and encoded: a decoded record is a dict of lists,
about five times its msgpack bytes); all of them are appended to a file under the run
directory (length-prefixed msgpack records), so range queries reach back to the start of
the run and a restarted service continues its numbering. Reports read finished runs'
logs with :func:`read_log`.
"""

from __future__ import annotations

import struct
import threading
from array import array
from collections import deque
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from shared.codec import DecodeError, decode, encode

_LEN = struct.Struct("<I")


def _records(data: bytes) -> Iterator[tuple[int, int, dict[str, Any]]]:
    """(start, end, record) of each whole record in order, up to the first one cut short
    by a crash, unreadable or out of sequence."""
    pos = seq = 0
    while pos + _LEN.size <= len(data):
        (size,) = _LEN.unpack_from(data, pos)
        end = pos + _LEN.size + size
        if end > len(data):
            return
        try:
            record = decode(data[pos + _LEN.size:end])
        except DecodeError:
            return
        if not isinstance(record, dict) or record.get("seq") != seq:
            return
        yield pos, end, record
        pos, seq = end, seq + 1


def read_log(path: Path) -> list[dict[str, Any]]:
    """Every whole record of a log file, read only (for reports of a finished run)."""
    return [record for _, _, record in _records(path.read_bytes())] if path.exists() else []


class ExperienceLog:
    def __init__(self, path: Path | None, memory: int = 100_000) -> None:
        self.path = path
        self._memory: deque[bytes] = deque(maxlen=memory)  # encoded records
        self._offsets = array("q")  # file offset of seq i (8 bytes each, not an int object)
        self._lock = threading.Lock()
        self._fh = None
        self._count = 0
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            self._load()
            self._fh = path.open("ab")

    @property
    def next_seq(self) -> int:
        return self._count

    def _load(self) -> None:
        assert self.path is not None
        if not self.path.exists():
            return
        data = self.path.read_bytes()
        pos = 0
        for start, end, _ in _records(data):
            self._offsets.append(start)
            self._memory.append(data[start + _LEN.size:end])
            pos = end
        self._count = len(self._offsets)
        if pos != len(data):
            with self.path.open("r+b") as fh:
                fh.truncate(pos)

    def append(self, record: dict[str, Any]) -> None:
        """``record['seq']`` must be :attr:`next_seq`."""
        body = encode(record)
        with self._lock:
            if self._fh is not None:
                self._offsets.append(self._fh.tell())
                self._fh.write(_LEN.pack(len(body)) + body)
                self._fh.flush()
            self._count += 1
            self._memory.append(body)

    def range(self, first: int, last: int, limit: int = 10_000) -> list[dict[str, Any]]:
        """Experiences first..last inclusive (at most ``limit``)."""
        with self._lock:
            total = self.next_seq
            last = min(last, total - 1, first + limit - 1)
            if first > last or first < 0:
                return []
            oldest_in_memory = total - len(self._memory)
            if first >= oldest_in_memory:
                return [decode(self._memory[i - oldest_in_memory])
                        for i in range(first, last + 1)]
            if self.path is None:
                return []
            if self._fh is not None:
                self._fh.flush()
            offsets = self._offsets[first:last + 1]
        out = []
        with self.path.open("rb") as fh:
            fh.seek(offsets[0])
            for _ in offsets:
                (size,) = _LEN.unpack(fh.read(_LEN.size))
                out.append(decode(fh.read(size)))
        return out

    def close(self) -> None:
        with self._lock:
            if self._fh is not None:
                self._fh.close()
                self._fh = None
