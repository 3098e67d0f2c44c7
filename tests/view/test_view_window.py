"""The live view's gate keeps the static part and a rolling window only, and hands a browser that comes late just
that (issue 30): a real view (Rerun's SDK and web viewer, the aiohttp gate) fed a synthetic session of 90 s of
data, read back over HTTP as a browser's page reads it, with Rerun's own reader. No group, no browser: cheap."""

from __future__ import annotations

import tempfile
import urllib.request
from pathlib import Path

import numpy as np
import pytest

rerun = pytest.importorskip("rerun", reason="the view's extra is not installed: pip install 'isac-arch[view]'")

from isac_arch.body import load_body  # noqa: E402
from isac_arch.messages import Envelope, JointState, MarkRun, Marks  # noqa: E402
from isac_arch.view import View  # noqa: E402
from isac_arch.view._serve import BACKLOG_S, KEY_EVERY_S  # noqa: E402

T0 = 1.8e9  # the senders' clock at the session's start, s since the epoch
SESSION_S = 90.0


def _env(kind: str, source: str, t: float, seq: int, payload) -> Envelope:
    return Envelope(kind=kind, source=source, robot="r", t=t, seq=seq, payload=payload)


def _frames(body: bytes) -> list[bytes]:
    out, at = [], 0
    while len(body) - at >= 4:
        n = int.from_bytes(body[at:at + 4], "little")
        out.append(body[at + 4:at + 4 + n])
        at += 4 + n
    return out


def _read(files: list[bytes]) -> tuple[dict[str, list], int]:
    """entity path -> its record batches of the recording, each file read by Rerun's ``RrdReader``; and how many
    files held a blueprint."""
    from rerun.chunk import RrdReader

    out: dict[str, list] = {}
    blueprints = 0
    with tempfile.TemporaryDirectory() as d:
        seg = Path(d) / "f.rrd"
        for f in files:
            seg.write_bytes(f)
            reader = RrdReader(seg)
            blueprints += bool(reader.blueprints())
            for store in reader.recordings():
                for chunk in reader.stream(store=store):
                    out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch())
    return out, blueprints


def _times(batches: list) -> list[float]:
    """The ``time`` timeline's values of the batches' rows, s (none for static data)."""
    ts = []
    for b in batches:
        if "time" in b.schema.names:
            ts += [v / 1e9 for v in b.column("time").cast("int64").to_pylist() if v is not None]  # ns
    return ts


def test_the_live_gate_keeps_the_static_part_and_a_window_and_a_late_browser_gets_just_that():
    body = load_body()
    n = len(body.joints)
    view = View(body, robot="r")
    try:
        head = view.stream.size  # the static part: the store's info, the blueprint, the body
        assert head > 0
        kept = {}  # data second -> bytes kept
        seq = 0
        for i in range(int(SESSION_S * 20)):  # joint angles at 20 a second, the arm always moving
            t = T0 + i / 20
            q = [0.3 * np.sin(0.5 * t + j) for j in range(n)]
            view.feed.take("isac/r/sensor/joint_state", _env("joint_state", "sim", t, seq, JointState(q=q, t_sim=t - T0)),
                           JointState(q=q, t_sim=t - T0))
            seq += 1
            if i == 20:  # ink laid once, at 1 s: 30 points of one run, never again
                m = Marks(observer="page", layer="sheet", generation=0, t_sim=1.0, t_seen=t,
                          runs=[MarkRun(index=0, start=0, points=[[10.0 + k, 20.0] for k in range(30)])])
                view.feed.take("isac/r/marks/page", _env("marks", "actuator", t, seq, m), m)
                seq += 1
            if i % 10 == 9:
                view.pump(force=True)  # a hand-over each 0.5 s, as a browser's asks would make
            if i % 20 == 19:
                kept[i // 20 + 1] = view.stream.size
        print("\nthe gate's kept bytes by seconds of data:", {s: kept[s] for s in range(10, 91, 10)},
              f"head {head}, appended {view.stream.appended}")
        # the bytes kept stop growing: the last 30 s keep no more than the 30 s before them, while the bytes
        # appended kept growing all along
        assert view.stream.appended > 3 * view.stream.size, (view.stream.appended, view.stream.size)
        late = max(v for s, v in kept.items() if s > 60)
        before = max(v for s, v in kept.items() if 30 < s <= 60)
        assert late <= 1.1 * before, (before, late, kept)
        assert late > head

        # a browser that comes now is handed the static part, the state as of the newest key, and the data since
        req = urllib.request.Request(view.url.split("/?")[0] + "/live.frames?from=0",
                                     headers={"Cookie": f"isac_view={view.token}"})
        with urllib.request.urlopen(req, timeout=30) as resp:
            files = _frames(resp.read())
            assert int(resp.headers["X-Isac-Next"]) == view.stream.next_seq
        assert len(files) < len(view.stream.files) < view.stream.next_seq
        rrd, blueprints = _read(files)
        assert blueprints >= 1  # the view's layout
        assert any(k.startswith("/world/fixed/") for k in rrd), sorted(rrd)  # the body, logged static
        assert "/joints" in rrd and "/world/arm" in rrd
        t_end = T0 + SESSION_S
        joint_t = _times(rrd["/joints"])
        assert joint_t and max(joint_t) >= t_end - 1.0
        assert min(joint_t) >= t_end - (BACKLOG_S + KEY_EVERY_S + 1.0), t_end - min(joint_t)
        # the marks laid 89 s ago are there (the snapshot's), with its 30 points; so is the agents' table
        marks = rrd.get("/surface/sheet/marks/0", [])
        assert marks and min(_times(marks)) >= t_end - (BACKLOG_S + KEY_EVERY_S + 1.0)
        strips = [v for b in marks for name in b.schema.names if name.endswith("strips")
                  for v in b.column(name).to_pylist() if v]
        assert strips and len(strips[-1][0]) == 30
        assert "/status/agents" in rrd
    finally:
        view.close()


def test_a_replay_keeps_the_whole_file():
    view = View(load_body(), robot="r", replay=True)
    try:
        for i in range(3):
            view.stream.append(b"x" * 10, t=T0 + 100.0 * i)
        assert view.stream.size == view.stream.appended
        with pytest.raises(ValueError, match="head, key or delta"):
            view.stream.append(b"x", kind="static")
    finally:
        view.close()
