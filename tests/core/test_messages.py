import math

import numpy as np
import pytest

from isac_arch.messages import (
    SCHEMA_VERSION, ErrorEvent, JointState, MessageError, NdArray, Reply, Request, Setpoint, TextCommand,
    decode, encode, make,
)


def _wire(p, **kw):
    return encode(make(p, source="t", robot="r", seq=3, **kw))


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
    (lambda b: b.replace(b"[0.1,", b"["), "at least 6 items"),
    (lambda b: b.replace(b'"t_sim"', b'"t_simm"'), "t_sim"),
])
def test_invalid_messages_say_why(mutate, reason):
    raw = _wire(JointState(q=[0.1, 0.2, 0.3, 0.4, 0.5, 0.6], t_sim=0.0))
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
