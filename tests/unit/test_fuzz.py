"""Property-based fuzzing of the codec and of every subscriber's parsing path: whatever
arrives, the result is a valid message or a counted rejection, never an exception."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from shared.codec import encode
from tests.unit.fuzz_targets import SPEC, TARGETS, deliver, mutate

plain = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**64), 2**64) | st.floats()
    | st.text(max_size=20) | st.binary(max_size=20),
    lambda children: st.lists(children, max_size=5)
    | st.dictionaries(st.text(max_size=8), children, max_size=5),
    max_leaves=30,
)


def _encode_any(obj: object) -> bytes:
    try:
        return msgpack.packb(obj, use_bin_type=True)
    except (OverflowError, TypeError, ValueError):
        return b"\xc1"


@pytest.mark.parametrize("name, msg_type, check, valid", TARGETS, ids=[t[0] for t in TARGETS])
def test_valid_example_is_accepted(name, msg_type, check, valid) -> None:
    assert deliver(encode(valid), msg_type, check) == "accepted"


@pytest.mark.parametrize("name, msg_type, check, valid", TARGETS, ids=[t[0] for t in TARGETS])
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.binary(max_size=300))
def test_random_bytes(name, msg_type, check, valid, data: bytes) -> None:
    assert deliver(data, msg_type, check).startswith("rejected:")


@pytest.mark.parametrize("name, msg_type, check, valid", TARGETS, ids=[t[0] for t in TARGETS])
@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(obj=plain)
def test_arbitrary_msgpack(name, msg_type, check, valid, obj: object) -> None:
    deliver(_encode_any(obj), msg_type, check)  # must not raise


@pytest.mark.parametrize("name, msg_type, check, valid", TARGETS, ids=[t[0] for t in TARGETS])
@settings(max_examples=200, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(seed=st.integers(0, 2**32 - 1), cut=st.integers(0, 400))
def test_mutated_and_truncated_valid_messages(name, msg_type, check, valid, seed: int,
                                               cut: int) -> None:
    rng = np.random.default_rng(seed)
    changed = mutate(valid, rng)
    try:
        payload = encode(changed)
    except (TypeError, OverflowError, ValueError):
        return  # not even encodable: nothing could send it
    outcome = deliver(payload, msg_type, check)
    if outcome == "accepted" and "state" in changed:
        assert SPEC.state_problem(changed["state"]) is None  # accepted means it fits
    deliver(payload[: cut % (len(payload) + 1)], msg_type, check)
