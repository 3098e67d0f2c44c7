"""The agents' bounded intake (isac_arch.blackboard.Inbox): what waits, what is refused, what is said."""

import queue

import pytest

from isac_arch.blackboard import BadMessage, Dropped, Inbox, Incoming
from isac_arch.messages import JointState, Setpoint, encode_payload


def _wire(p, seq=0):
    return encode_payload(p, source="t", robot="r", seq=seq)


def _drain(inbox):
    out = []
    while True:
        try:
            out.append(inbox.get_nowait())
        except queue.Empty:
            return out


def test_a_queue_key_keeps_order_up_to_its_bound_then_refuses_and_says_how_many_once():
    inbox = Inbox(limit=5, report_every_s=3600)
    for i in range(12):
        inbox.offer("k", _wire(Setpoint(q=[0.01 * i] * 6), seq=i), "queue")
    items = _drain(inbox)
    taken = [m for m in items if isinstance(m, Incoming)]
    assert [m.env.seq for m in taken] == [0, 1, 2, 3, 4]  # the first five, in order; the newest refused
    reports = [m for m in items if isinstance(m, Dropped)]
    assert len(reports) == 1 and reports[0].count == 7 and reports[0].key == "k"
    assert inbox.refused == {"k": 7}
    # once taken out, the key has room again
    inbox.offer("k", _wire(Setpoint(q=[0.0] * 6), seq=99), "queue")
    assert _drain(inbox)[0].env.seq == 99


def test_one_flooded_key_does_not_take_the_room_of_another():
    inbox = Inbox(limit=3, report_every_s=3600)
    for i in range(100):
        inbox.offer("flood", b"garbage", "queue")
    inbox.offer("cmd", _wire(Setpoint(q=[0.0] * 6)), "queue")
    items = _drain(inbox)
    assert sum(isinstance(m, BadMessage) for m in items) == 3  # decoded only when taken out
    assert any(isinstance(m, Incoming) and m.key == "cmd" for m in items)


def test_a_latest_key_keeps_only_the_newest_sample():
    inbox = Inbox(limit=2)
    for i in range(50):
        inbox.offer("s", _wire(JointState(q=[0.0] * 6, t_sim=0.002 * i), seq=i), "latest")
    items = _drain(inbox)
    assert len(items) == 1 and items[0].payload.t_sim == pytest.approx(0.002 * 49)


def test_the_byte_budget_bounds_the_whole_inbox():
    inbox = Inbox(limit=1000, max_bytes=1000, report_every_s=3600)
    for i in range(100):
        inbox.offer(f"k{i % 10}", b"x" * 100, "queue")
    items = _drain(inbox)
    assert sum(isinstance(m, BadMessage) for m in items) == 10
    assert sum(m.count for m in items if isinstance(m, Dropped)) == 90


def test_latest_by_source_keeps_each_senders_newest_so_a_flood_cannot_hide_a_percept():
    from isac_arch.messages import ForceState

    inbox = Inbox(max_sources=4)
    real = encode_payload(ForceState(force=[0.0] * 3, torque=[0.0] * 3, contact=True, contact_force=30.0, t_sim=1.0),
                          source="wrist", robot="r", seq=0)
    flood = encode_payload(ForceState(force=[0.0] * 3, torque=[0.0] * 3, contact=False, t_sim=0.0),
                           source="flood", robot="r", seq=0)
    inbox.offer("f", real, "latest_by_source")  # the wrist sensor was heard before the flood began
    _drain(inbox)
    for i in range(100):
        inbox.offer("f", flood, "latest_by_source")
        inbox.offer("f", b"garbage", "latest_by_source")
        if i == 50:
            inbox.offer("f", real, "latest_by_source")
        for k in range(10):  # forged sources beyond the bound share one slot
            inbox.offer("f", flood.replace(b"flood", f"fl{k:03d}".encode()), "latest_by_source")
    items = _drain(inbox)
    assert all(m.key == "f" for m in items)
    assert len(items) <= 4 + 1
    assert any(isinstance(m, Incoming) and m.env.source == "wrist" and m.payload.contact_force == 30.0
               for m in items)
