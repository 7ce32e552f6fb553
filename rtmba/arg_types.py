"""argparse types the commands share, with messages a person can act on."""

from __future__ import annotations

import argparse


def positive_int(text: str) -> int:
    """A whole number >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} must be at least 1")
    return value


def positive_float(text: str) -> float:
    """A number > 0."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not value > 0:
        raise argparse.ArgumentTypeError(f"{value} must be greater than 0")
    return value


def shard_of(text: str) -> tuple[int, int]:
    """``i/S``: shard i (from 0) of S."""
    shard, sep, shards = text.partition("/")
    try:
        i, n = int(shard), int(shards)
    except ValueError:
        i = n = -1
    if not sep or n < 1 or not 0 <= i < n:
        raise argparse.ArgumentTypeError(f"{text!r} is not i/S with 0 <= i < S (e.g. 0/2: the "
                                         "first of two shards)")
    return i, n
