import math

import numpy as np
import pytest

import struct

from isac_arch.messages import (
    SCHEMA_VERSION, ErrorEvent, ForceState, JointState, MessageError, NdArray, Reply, Request, Setpoint,
    TextCommand, decode, encode, make,
)


def _wire(p, **kw):
    return encode(make(p, source="t", robot="r", seq=3, **kw))


def _json_wire(p, **kw):
    # the JSON form every kind accepts (a hand-written percept), whatever form its publisher uses
    return make(p, source="t", robot="r", seq=3, **kw).model_dump_json().encode()


def test_round_trip_keeps_header_and_payload():
    env, p = decode(_wire(JointState(q=[0.1, -0.2, 0.3, 0.4, 0.5, -0.6], t_sim=1.25), t=42.0))
    assert (env.kind, env.v, env.source, env.robot, env.seq, env.t) == ("joint_state", SCHEMA_VERSION, "t", "r", 3, 42.0)
    assert p.q == [0.1, -0.2, 0.3, 0.4, 0.5, -0.6] and p.t_sim == 1.25


@pytest.mark.parametrize("mutate, reason", [
    (lambda b: b"{not json", "not JSON"),
    (lambda b: b"[1, 2]", "expected a JSON object"),
    (lambda b: b.replace(b'"v":1', b'"v":9'), "schema version 9 is not supported"),
    (lambda b: b.replace(b'"joint_state"', b'"joint_stat"'), "unknown message kind 'joint_stat'"),
    (lambda b: b.replace(b"[0.1,", b"[NaN,"), "finite"),
    (lambda b: b.replace(b"[0.1,0.2,0.3,0.4,0.5,0.6]", b"[]"), "at least 1 item"),
    (lambda b: b.replace(b"[0.1,", b"[" + b"0.1," * 40), "at most 32 items"),
    (lambda b: b.replace(b'"t_sim"', b'"t_simm"'), "t_sim"),
])
def test_invalid_messages_say_why(mutate, reason):
    raw = _json_wire(JointState(q=[0.1, 0.2, 0.3, 0.4, 0.5, 0.6], t_sim=0.0))
    with pytest.raises(MessageError) as ei:
        decode(mutate(raw))
    assert reason in str(ei.value)


def test_nan_setpoint_refused_at_construction_and_on_the_wire():
    with pytest.raises(ValueError):
        Setpoint(q=[0, 0, math.nan, 0, 0, 0])
    raw = _wire(Setpoint(q=[0.0] * 6)).replace(b"[0.0,", b"[Infinity,")
    with pytest.raises(MessageError, match="finite"):
        decode(raw)


def test_arrays_travel_bit_identical():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(300, 7))
    a[3, 2] = np.nan
    b = np.arange(10, dtype=np.int16)
    req = Request(op="put", arrays={"a": NdArray.from_numpy(a), "b": NdArray.from_numpy(b)})
    _, p = decode(_wire(req))
    a2, b2 = p.arrays["a"].to_numpy(), p.arrays["b"].to_numpy()
    assert a2.tobytes() == a.tobytes() and a2.dtype == a.dtype and a2.shape == a.shape
    assert b2.tobytes() == b.tobytes() and b2.dtype == np.int16


def test_object_arrays_refused():
    with pytest.raises(MessageError, match="dtype object"):
        NdArray.from_numpy(np.array([{}, None], dtype=object))


def test_every_kind_round_trips():
    for p in (TextCommand(text="write six"), ErrorEvent(code="x", message="y"), Reply(ok=True, data={"a": [1]})):
        env, q = decode(_wire(p))
        assert q == p and env.kind == type(p).kind


def test_sensor_samples_travel_as_binary_frames_equal_to_their_json():
    from isac_arch.messages import expect_joints

    # any body's count: a group test run before in this process may have set its body's (Blackboard.connect)
    expect_joints(None)
    samples = [JointState(q=[0.1, -0.2, 0.3, 0.4, 0.5, -0.6], t_sim=1.25),
               JointState(q=[0.0] * 6, t_sim=0.0, qd=[1.0, 2, 3, 4, 5, 6]),
               JointState(q=[0.1, -0.2, 0.3, 0.4, 0.5, -0.6, 0.7], t_sim=2.5, qd=[1.0, 2, 3, 4, 5, 6, 7]),  # 7 joints
               JointState(q=[0.3], t_sim=0.0),
               ForceState(force=[1.0, -2.0, 3.5], torque=[0.0, 0.0, 0.1], contact=True, contact_force=2.5, t_sim=3.0),
               ForceState(force=[0.0] * 3, torque=[0.0] * 3, contact=False, t_sim=0.5)]
    for p in samples:
        raw = _wire(p, t=42.0)
        assert raw[:1] == b"\x00" and len(raw) < len(_json_wire(p, t=42.0))
        env, q = decode(raw)
        env_j, q_j = decode(_json_wire(p, t=42.0))
        assert q == p == q_j and env == env_j
        assert env.model_dump() == env_j.model_dump() and env.model_dump_json() == env_j.model_dump_json()


@pytest.mark.parametrize("mutate, reason", [
    (lambda b: b[:-8] + struct.pack("<d", math.nan), "NaN or infinite"),
    (lambda b: b[:-8] + struct.pack("<d", math.inf), "NaN or infinite"),
    (lambda b: b[:-1], "frame size"),
    (lambda b: b + b"\x00", "frame size"),
    (lambda b: b[:4], "too short"),
    (lambda b: b[:2] + b"\x09" + b[3:], "unknown binary message kind code 9"),
    (lambda b: b[:3] + b"\x07" + b[4:], "schema version 7 of the binary frame is not supported"),
    (lambda b: b[:25] + b"\x00" + b[26:], "1-32 joints"),
    (lambda b: b[:25] + b"\x07" + b[26:], "frame size"),
    (lambda b: b[:4] + b"\x00" + b[6:], "empty source"),
    (lambda b: b[:5] + b"\xff" + b[6:], "not UTF-8"),
    (lambda b: b[:24] + b"\x02" + b[25:], "flag"),
])
def test_invalid_binary_frames_say_why(mutate, reason):
    raw = _wire(JointState(q=[0.1, 0.2, 0.3, 0.4, 0.5, 0.6], t_sim=0.0))
    assert raw[24] == 0  # the has-qd flag: after magic, kind, v, "t", "r", seq and t
    with pytest.raises(MessageError) as ei:
        decode(mutate(raw))
    assert reason in str(ei.value)


def test_a_force_frame_with_a_contact_flag_of_two_is_refused():
    raw = _wire(ForceState(force=[0.0] * 3, torque=[0.0] * 3, contact=True, t_sim=0.0))
    with pytest.raises(MessageError, match="contact"):
        decode(raw[:24] + b"\x02" + raw[25:])


# -- strict input: a number is a number, sizes are bounded ------------------------------------------------------
def _joint_json(q, t_sim=0.0):
    import json
    return json.dumps({"kind": "joint_state", "v": SCHEMA_VERSION, "source": "t", "robot": "r", "t": 1.0, "seq": 0,
                       "payload": {"q": q, "t_sim": t_sim}})


@pytest.mark.parametrize("q, t_sim, what", [
    ([True, 0, 0, 0, 0, 0], 0.0, "q.0: Input should be a valid number (got True)"),
    (["0.1", 0, 0, 0, 0, 0], 0.0, "q.0: Input should be a valid number (got '0.1')"),
    ([0, 0, 0, 0, 0, 0], "0.1", "t_sim: Input should be a valid number (got '0.1')"),
    ([0, 0, 0, 0, 0, 0], False, "t_sim: Input should be a valid number (got False)"),
])
def test_bools_and_numeric_strings_are_not_numbers(q, t_sim, what):
    from isac_arch.messages import payload_from
    with pytest.raises(MessageError) as ei:  # JSON
        decode(_joint_json(q, t_sim))
    assert what in ei.value.reason and "\n" not in ei.value.reason
    with pytest.raises(MessageError) as ei:  # Python data
        payload_from("joint_state", {"q": q, "t_sim": t_sim})
    assert what in ei.value.reason and "\n" not in ei.value.reason


def test_ints_stay_fine_for_floats_and_flags_must_be_bools():
    from isac_arch.messages import payload_from
    _, p = decode(_joint_json([0, 1, 2, 3, 4, 5], 2))
    assert p.q == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0] and p.t_sim == 2.0
    assert payload_from("setpoint", {"q": [0, 0, 0, 0, 0, 1]}).q[5] == 1.0
    with pytest.raises(MessageError, match="contact"):
        payload_from("force", {"force": [0, 0, 0], "torque": [0, 0, 0], "contact": 1, "t_sim": 0})
    with pytest.raises(MessageError, match="ok"):
        payload_from("reply", {"ok": "yes"})
    with pytest.raises(MessageError, match="seq"):
        decode(_joint_json([0] * 6).replace('"seq": 0', '"seq": "0"'))


def test_strings_lists_and_arrays_are_bounded():
    from isac_arch.messages import MAX_ARRAY_BYTES, payload_from
    with pytest.raises(MessageError, match="request_id"):
        payload_from("text_command", {"text": "write six", "request_id": "x" * 10_000})
    with pytest.raises(MessageError, match="code"):
        payload_from("error", {"code": "c" * 1000, "message": "m"})
    with pytest.raises(MessageError, match="arrays"):
        payload_from("request", {"op": "put", "arrays": {f"a{i}": {"npy_b64": ""} for i in range(1000)}})
    with pytest.raises(MessageError, match=f"at most {MAX_ARRAY_BYTES} bytes"):
        NdArray.from_numpy(np.zeros(MAX_ARRAY_BYTES // 8 + 1))
    with pytest.raises(MessageError, match="npy_b64"):
        payload_from("request", {"op": "put", "arrays": {"a": {"npy_b64": "A" * (MAX_ARRAY_BYTES * 4 // 3 + 8)}}})
