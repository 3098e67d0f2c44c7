"""The LTM agent and `isac memory`, against a real group (router, spawned agent, SQLite on disk)."""

from __future__ import annotations

import base64
import json
import os
import signal
import threading
import time

import cv2
import numpy as np
import pytest

from isac_arch.blackboard import QueryFailed
from isac_arch.memory import LtmStore
from isac_arch.messages import Reply, decode

pytestmark = pytest.mark.slow


def _png(seed: int) -> bytes:
    img = (np.random.default_rng(seed).random((24, 32, 3)) * 255).astype(np.uint8)
    ok, buf = cv2.imencode(".png", img)
    assert ok
    return buf.tobytes()


def _odd_arrays() -> dict[str, np.ndarray]:
    nan_payload = np.array([np.nan, 1.5, -0.0, np.inf], dtype=np.float64)
    nan_payload.view(np.uint64)[0] = 0x7FF8_0000_DEAD_BEEF  # a NaN with a payload: must survive bit for bit
    return {
        "theta": np.random.default_rng(1).standard_normal((300, 7)),
        "nan_payload": nan_payload,
        "f32_fortran": np.asfortranarray(np.random.default_rng(2).random((5, 3)).astype(np.float32)),
        "big_endian": np.arange(-6, 6, dtype=">i2").reshape(3, 4),
        "mask": np.array([True, False, True]),
        "scalar": np.array(3.25),
        "empty": np.zeros((0, 7)),
        "png_page": np.frombuffer(_png(0), dtype=np.uint8),
    }


def _identical(a: np.ndarray, b: np.ndarray) -> bool:
    return a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes()


def test_round_trip_bit_identical_events_and_refusals(group_factory):
    with group_factory(agents=["ltm"]) as g:
        changed = g.listen("ltm/changed")
        label_events = g.listen("event/label_changed")
        arrays = _odd_arrays()
        r = g.request("ltm.query", "put", {"memory": "episodic", "kind": "demonstration", "meta": {"writer": "w1"},
                                           "skill": "writing"}, arrays=arrays)
        assert r.ok, r.error
        ep = r.data["id"]
        assert ep == "ep-000001" and r.data["status"] == "unlabelled" and r.data["label"] is None
        ev = g.wait_for(lambda m: m.payload.name == "stored", 5, inbox=changed)
        assert ev.payload.data == {"id": ep, "memory": "episodic", "kind": "demonstration", "label": None,
                                   "status": "unlabelled", "skill": "writing"}

        back = g.request("ltm.query", "get", {"id": ep})
        assert back.ok and back.data["meta"] == {"writer": "w1"}
        got = {k: v.to_numpy() for k, v in back.arrays.items()}
        assert got.keys() == arrays.keys()
        assert all(_identical(arrays[k], got[k]) for k in arrays), "arrays changed on the way through the agent"
        assert got["nan_payload"].view(np.uint64)[0] == 0x7FF8_0000_DEAD_BEEF
        assert g.request("ltm.query", "get", {"id": ep, "arrays": False}).arrays == {}

        model = g.request("ltm.query", "put", {"memory": "procedural", "kind": "behaviour_model", "label": "6",
                                               "skill": "writing", "parent": ep},
                          arrays={"W": np.ones((25, 6))}).data["id"]
        assert model == "proc-000001"
        listed = g.request("ltm.query", "list", {"memory": "procedural"}).data
        assert [e["id"] for e in listed] == [model] and listed[0]["parent"] == ep
        assert listed[0]["array_names"] == ["W"]
        assert g.request("ltm.query", "count", {}).data == {"count": 2}
        assert g.request("ltm.query", "count", {"label": "6"}).data == {"count": 1}

        rel = g.request("ltm.query", "relabel", {"id": model, "label": "9"})
        assert rel.ok and rel.data["label"] == "9" and rel.data["meta"]["label_history"][0]["label"] == "6"
        ev = g.wait_for(lambda m: m.payload.name == "relabelled", 5, inbox=changed)
        assert ev.payload.data["id"] == model and ev.payload.data["old_label"] == "6"
        lc = g.wait_for(lambda m: True, 5, inbox=label_events)
        assert lc.payload.name == "label_changed" and lc.payload.data["label"] == "9"
        # relabelling an episode is not a behaviour model's label change
        assert g.request("ltm.query", "relabel", {"id": ep, "label": "6"}).ok
        g.wait_for(lambda m: m.payload.name == "relabelled" and m.payload.data["id"] == ep, 5, inbox=changed)
        assert label_events.empty()

        assert g.request("ltm.query", "update_status", {"id": ep, "status": "reviewed"}).data["status"] == "reviewed"
        assert g.request("ltm.query", "update_meta", {"id": ep, "patch": {"q": 1}}).data["meta"]["q"] == 1
        assert g.wait_for(lambda m: m.payload.name == "updated", 5, inbox=changed).payload.data["id"] == ep

        # refusals name the argument, what was expected and what came; the agent keeps serving
        bad = g.request("ltm.query", "put", {"memory": "semantik", "kind": "label"})
        assert not bad.ok and "'memory'" in bad.error and "procedural" in bad.error and "semantik" in bad.error
        bad = g.request("ltm.query", "put", {"memory": "semantic"})
        assert not bad.ok and "'kind'" in bad.error and "required" in bad.error
        bad = g.request("ltm.query", "list", {"lable": "6"})
        assert not bad.ok and "'lable'" in bad.error and "label" in bad.error
        bad = g.request("ltm.query", "get", {"id": 42})
        assert not bad.ok and "'id'" in bad.error and "42" in bad.error and "int" in bad.error
        bad = g.request("ltm.query", "get", {"id": "ep-999999"})
        assert not bad.ok and "ep-999999" in bad.error
        bad = g.request("ltm.query", "put", {"memory": "episodic", "kind": "x", "parent": "ep-777777"})
        assert not bad.ok and "ep-777777" in bad.error
        bad = g.request("ltm.query", "put", {"memory": "episodic", "kind": "x"},
                        arrays={"o": np.array(["a", "bc"])})
        assert bad.ok  # fixed-size strings are fine; object arrays cannot even travel
        # NaN in meta: only raw JSON can carry it (pydantic writes NaN as null); the store refuses it clearly
        raw = (b'{"kind":"request","v":1,"source":"t","robot":"' + g.cfg.robot.encode()
               + b'","t":1.0,"seq":0,"payload":{"op":"put","args":{"memory":"episodic","kind":"x",'
               b'"meta":{"score":NaN}},"arrays":{}}}')
        replies = list(g.bb.session.get(g.key("ltm.query"), payload=raw, timeout=5))
        rep = decode(replies[0].ok.payload.to_bytes())[1]
        assert isinstance(rep, Reply) and not rep.ok and "NaN" in rep.error and "meta" in rep.error

        assert g.request("ltm.query", "delete", {"id": model}).ok
        assert g.wait_for(lambda m: m.payload.name == "removed", 5, inbox=changed).payload.data["id"] == model
        integ = g.request("ltm.query", "integrity", {}).data
        assert integ["ok"] and integ["result"] == "ok" and integ["count"] == 2
        assert g.agent("ltm")["restarts"] == 0


def test_cli_reads_and_relabels_with_the_group_running_and_stopped(group_factory, tmp_path):
    png_a, png_b = _png(1), _png(2)
    theta = np.random.default_rng(3).standard_normal((300, 7))
    with group_factory(agents=["ltm"]) as g:
        ep = g.request("ltm.query", "put", {
            "memory": "episodic", "kind": "demonstration", "skill": "writing",
            "meta": {"writer": "w9", "figures": {"spatial": base64.b64encode(png_b).decode()}}},
            arrays={"theta": theta, "figure_embedding": np.frombuffer(png_a, np.uint8)}).data["id"]
        model = g.request("ltm.query", "put", {"memory": "procedural", "kind": "behaviour_model", "label": "1",
                                               "parent": ep}, arrays={"W": np.eye(6)}).data["id"]
        changed = g.listen("ltm/changed")
        label_events = g.listen("event/label_changed")

        ls = json.loads(g.cli("memory", "ls", "--json").stdout)
        assert ls["via"] == "agent" and [e["id"] for e in ls["entries"]] == [ep, model]
        ls = json.loads(g.cli("memory", "ls", "--kind", "procedural", "--label", "1", "--json").stdout)
        assert [e["id"] for e in ls["entries"]] == [model]
        r = g.cli("memory", "ls", "--kind", "proceduralish", check=False)
        assert r.returncode == 2 and "procedural" in r.stderr

        out = json.loads(g.cli("memory", "relabel", model, "7", "--json").stdout)
        assert out["via"] == "agent" and out["label"] == "7" and out["old_label"] == "1"
        # through the agent: the change is announced
        ev = g.wait_for(lambda m: m.payload.name == "relabelled", 5, inbox=changed)
        assert ev.payload.data["id"] == model and ev.payload.data["label"] == "7"
        assert g.wait_for(lambda m: True, 5, inbox=label_events).payload.data["old_label"] == "1"

        show = json.loads(g.cli("memory", "show", ep, "--json").stdout)
        assert show["via"] == "agent" and show["arrays"]["theta"] == {"dtype": "<f8", "shape": [300, 7]}
        exp = json.loads(g.cli("memory", "export", ep, "--out", str(tmp_path / "out" / "ep1.npz"),
                               "--json").stdout)
        with np.load(exp["npz"]) as z:
            assert _identical(z["theta"], theta)
        assert json.loads(open(exp["json"]).read())["meta"]["writer"] == "w9"
        pngs = {os.path.basename(p): open(p, "rb").read() for p in exp["png"]}
        assert pngs == {"ep1_figure_embedding.png": png_a, "ep1_meta_figures_spatial.png": png_b}
        assert cv2.imdecode(np.frombuffer(pngs["ep1_figure_embedding.png"], np.uint8), cv2.IMREAD_COLOR).shape \
            == (24, 32, 3)
        r = g.cli("memory", "show", "ep-424242", check=False)
        assert r.returncode == 1 and "ep-424242" in r.stderr

        assert g.stop() == 0  # the group is gone: the CLI goes to the file

        out = json.loads(g.cli("memory", "relabel", ep, "3", "--json").stdout)
        assert out["via"] == "file" and out["label"] == "3" and out["old_label"] is None
        ls = json.loads(g.cli("memory", "ls", "--json").stdout)
        assert ls["via"] == "file" and {e["id"]: e["label"] for e in ls["entries"]} == {ep: "3", model: "7"}
        assert json.loads(g.cli("memory", "rm", model, "--yes", "--json").stdout) == {"via": "file", "id": model,
                                                                              "removed": True}
        r = g.cli("memory", "ls")
        assert ep in r.stdout and model not in r.stdout
        with LtmStore(g.cfg.paths.ltm, readonly=True) as store:
            e = store.get(ep)
            assert e.label == "3" and e.status == "labelled" and model not in store
            assert _identical(e.arrays["theta"], theta)
            assert store.integrity_check() == "ok"


def test_kill_9_of_the_ltm_agent_mid_burst_loses_no_acknowledged_entry(group_factory):
    def arr(i: int) -> np.ndarray:
        return np.random.default_rng(1000 + i).standard_normal((300, 7))

    with group_factory(agents=["ltm"]) as g:
        acked: dict[str, tuple[int, float]] = {}  # id -> (i, monotonic time of the ack)
        failed, refused = [0], []
        stop = threading.Event()

        def writer() -> None:
            i = 0
            while not stop.is_set():
                try:
                    r = g.request("ltm.query", "put", {"memory": "episodic", "kind": "demonstration",
                                                       "meta": {"i": i}}, arrays={"theta": arr(i)}, timeout=3.0)
                    if r.ok:
                        acked[r.data["id"]] = (i, time.monotonic())
                    else:
                        refused.append(r.error)
                except QueryFailed:  # the agent is down: this put was never acknowledged
                    failed[0] += 1
                    time.sleep(0.02)
                i += 1

        th = threading.Thread(target=writer, daemon=True)
        th.start()
        try:
            g.wait_until(lambda: len(acked) >= 40, 30, "40 acknowledged puts")
            pid = g.agent("ltm")["pid"]
            os.kill(pid, signal.SIGKILL)
            t_kill = time.monotonic()
            g.wait_until(lambda: (a := g.agent("ltm"))["alive"] and a["restarts"] == 1 and a["pid"] != pid,
                         30, "ltm restarted once")
            g.wait_until(lambda: sum(t > t_kill for _, t in list(acked.values())) >= 10, 30,
                         "10 puts acknowledged by the restarted agent")
        finally:
            stop.set()
            th.join(10)
        assert not refused, refused[:3]
        before = {k: v for k, v in acked.items() if v[1] < t_kill}
        assert len(before) >= 40 and failed[0] >= 1, (len(before), failed[0])
        for entry_id, (i, _) in acked.items():
            r = g.request("ltm.query", "get", {"id": entry_id})
            assert r.ok, f"acknowledged {entry_id} lost: {r.error}"
            assert r.data["meta"] == {"i": i} and _identical(r.arrays["theta"].to_numpy(), arr(i))
        n = g.request("ltm.query", "count", {}).data["count"]
        attempts = len(acked) + failed[0]
        assert len(acked) <= n <= attempts  # at most the in-flight puts were stored without an ack
        assert g.request("ltm.query", "integrity", {}).data["result"] == "ok"
        ids = sorted(acked)
        assert len(set(ids)) == len(ids) and g.agent("ltm")["restarts"] == 1
    with LtmStore(g.cfg.paths.ltm, readonly=True) as store:
        assert store.integrity_check() == "ok" and store.count() == n
