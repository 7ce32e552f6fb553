"""The codec and the validation at the boundary."""

from __future__ import annotations

import msgpack
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shared.bus import Rejected, parse_message
from shared.codec import MAX_ARRAY_ELEMENTS, NDARRAY_EXT, DecodeError, decode, encode
from shared.description import EnvSpec, FeatureSpec
from shared.messages import SCHEMA_VERSION, Observation, Policy
from shared.validation import observation_check

SPEC = EnvSpec(name="t", num_actions=3, reward_min=-1, reward_max=1,
               features=(FeatureSpec(name="x", min=0, max=4), FeatureSpec(name="y", min=0, max=4)))


def obs(**over: object) -> dict:
    base = {"run": "r1", "env_id": "e", "seq": 3, "episode": 0, "step": 1, "state": [1.0, 2.0],
            "reward": -1.0, "last_action": 2}
    base.update(over)
    return Observation(**base).model_dump() if "v" not in over else base


@pytest.mark.parametrize("dtype", ["<f8", "<f4", "<i8", "<i4", "|u1", "|b1"])
def test_arrays_round_trip_with_dtype_and_shape(dtype: str) -> None:
    arr = (np.arange(24) % 3).astype(dtype).reshape(2, 3, 4)
    back = decode(encode({"a": arr, "n": [1, 2.5, "s", None]}))
    assert back["a"].dtype == arr.dtype and back["a"].shape == (2, 3, 4)
    assert np.array_equal(back["a"], arr)
    assert back["n"] == [1, 2.5, "s", None]


def test_big_endian_and_non_contiguous_arrays_are_normalised() -> None:
    arr = np.arange(10, dtype=">f8")[::2]
    back = decode(encode(arr))
    assert back.dtype == np.dtype("<f8")
    assert np.array_equal(back, np.arange(10.0)[::2])


def test_message_round_trip() -> None:
    policy = Policy(run="r", planner_id="p", version=4, states=np.zeros((2, 2)),
                    q=np.ones((2, 3)), full=True)
    back = parse_message(encode(policy.model_dump()), Policy, "r")
    assert back.version == 4 and back.full
    assert np.array_equal(back.q, np.ones((2, 3)))


def test_garbage_and_truncated_bytes_are_rejected() -> None:
    good = encode(obs())
    with pytest.raises(Rejected) as bad:
        parse_message(good[: len(good) // 2], Observation, "r1")
    assert bad.value.reason == "malformed"
    with pytest.raises(Rejected):
        parse_message(b"\xc1\xff\x00garbage", Observation, "r1")


def test_wrong_schema_kind_and_run_are_told_apart() -> None:
    data = obs()
    for change, reason in [({"v": SCHEMA_VERSION + 1}, "wrong_schema_version"),
                           ({"kind": "action"}, "wrong_kind"),
                           ({"run": "other"}, "wrong_run")]:
        with pytest.raises(Rejected) as err:
            parse_message(encode({**data, **change}), Observation, "r1")
        assert err.value.reason == reason
    with pytest.raises(Rejected) as err:
        parse_message(encode([1, 2, 3]), Observation, "r1")
    assert err.value.reason == "wrong_kind"


def test_invalid_fields_nan_and_context_checks() -> None:
    for change, reason in [({"state": [float("nan"), 1.0]}, "invalid"),
                           ({"reward": float("inf")}, "invalid"),
                           ({"seq": -1}, "invalid"),
                           ({"extra": 1}, "invalid")]:
        with pytest.raises(Rejected) as err:
            parse_message(encode({**obs(), **change}), Observation, "r1")
        assert err.value.reason == reason, change
    check = observation_check(SPEC)
    for change, reason in [({"state": [1.0, 2.0, 3.0]}, "wrong_dimension"),
                           ({"state": [9.0, 2.0]}, "out_of_range_state"),
                           ({"last_action": 7}, "out_of_range_action")]:
        with pytest.raises(Rejected) as err:
            parse_message(encode({**obs(), **change}), Observation, "r1", check)
        assert err.value.reason == reason, change


def test_huge_array_is_refused_before_allocation() -> None:
    header = msgpack.packb(["<f8", [MAX_ARRAY_ELEMENTS + 1], b""], use_bin_type=True)
    payload = msgpack.packb({"a": msgpack.ExtType(NDARRAY_EXT, header)}, use_bin_type=True)
    with pytest.raises(DecodeError) as err:
        decode(payload)
    assert err.value.reason == "too_large"


def test_array_with_lying_length_or_bad_dtype() -> None:
    for header in (["<f8", [4], b"\x00" * 8], ["object", [1], b"\x00"], ["<f8", "x", b""]):
        body = msgpack.packb(header, use_bin_type=True)
        with pytest.raises(DecodeError):
            decode(msgpack.packb(msgpack.ExtType(NDARRAY_EXT, body), use_bin_type=True))


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=512))
def test_random_bytes_never_escape_as_other_errors(payload: bytes) -> None:
    try:
        parse_message(payload, Observation, "r1", observation_check(SPEC))
    except Rejected:
        pass


def _records(n: int) -> list[dict]:
    """Records as the actor's loop makes them from validated observations."""
    rng = np.random.default_rng(5)
    return [{"seq": i, "episode": i // 40, "step": i % 40,
             "s": [float(x) for x in rng.integers(0, 5, 7)], "a": int(rng.integers(6)),
             "r": float(rng.choice([-1.0, -10.0, 20.0])),
             "s2": [float(x) for x in rng.integers(0, 5, 7)], "terminal": bool(i % 40 == 39),
             "truncated": False, "model_version": i - 1, "obs_seq": i + 1} for i in range(n)]


def test_an_experience_batch_built_in_wire_form_is_the_models_dump() -> None:
    from shared.messages import Experience, ExperienceBatch, experience_batch_wire

    records = _records(300)
    wire = experience_batch_wire("r1", "actor0", "actor0", "env0", records)
    model = ExperienceBatch(run="r1", source="actor0", experiences=[
        Experience(run="r1", actor_id="actor0", env_id="env0", **r) for r in records])
    assert wire == model.model_dump()
    assert decode(encode(wire)) == decode(encode(model.model_dump()))
    parsed = parse_message(encode(wire), ExperienceBatch, "r1")
    assert [e.seq for e in parsed.experiences] == list(range(300))
    assert parsed.experiences[7].s == records[7]["s"]


def test_a_record_with_a_field_no_experience_has_is_refused() -> None:
    from shared.messages import experience_batch_wire

    bad = [{**_records(1)[0], "reward": 1.0}]
    with pytest.raises(ValueError, match="reward"):
        experience_batch_wire("r1", "actor0", "actor0", "env0", bad)
