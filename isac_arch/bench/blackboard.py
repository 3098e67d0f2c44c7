"""Benchmark: isac-arch's blackboard layer against raw zenoh-python, across processes on loopback.

Round trip: this process publishes a joint-state-sized message on ``ping``; an echo process (spawned)
receives it and publishes it back on ``pong``. In "layer" mode both sides go through the whole layer
(envelope + pydantic validation on encode, decode + validation on receipt, the callback-to-queue hand-over
the agents use); in "raw" mode both sides move the same number of bytes with bare zenoh-python and a queue.
Throughput: a publisher process sends as fast as it can; this process counts what arrives and decodes it
(three runs of each mode, alternating; the median of each).
"""

from __future__ import annotations

import multiprocessing as mp
import queue
import socket
import time
from typing import Any

import numpy as np
import zenoh

from ..blackboard import zenoh_config
from ..config import ZenohConfig
from ..messages import JointState, decode, encode_payload

__all__ = ["bench_blackboard", "free_port"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _joint_state(i: int) -> JointState:
    q = [0.1 * k + 1e-6 * i for k in range(6)]
    return JointState(q=q, t_sim=i * 0.002)


def _client(ep: str) -> zenoh.Session:
    return zenoh.open(zenoh_config(ZenohConfig(listen=[ep]), role="client", connect=[ep]))


def _echo(ep: str, ready: Any, stop: Any) -> None:
    s = _client(ep)
    q: "queue.Queue[bytes]" = queue.Queue()
    sub = s.declare_subscriber("bench/ping", lambda smp: q.put(smp.payload.to_bytes()))
    pub_raw = s.declare_publisher("bench/pong/raw")
    pub_layer = s.declare_publisher("bench/pong/layer")
    ready.set()
    seq = 0
    while not stop.is_set():
        try:
            raw = q.get(timeout=0.1)
        except queue.Empty:
            continue
        # one echo serves both modes, so raw and layer round trips share processes, router and moment
        if raw[:1] == b"R":
            pub_raw.put(raw[1:])
        else:
            env, p = decode(raw)
            seq += 1
            pub_layer.put(encode_payload(p, source="echo", robot="bench", seq=seq))  # as Blackboard.publish
    sub.undeclare()
    pub_raw.undeclare()
    pub_layer.undeclare()
    s.close()


def _flood(ep: str, mode: str, n: int, ready: Any, go: Any) -> None:
    s = _client(ep)
    pub = s.declare_publisher("bench/flood")
    ready.set()
    go.wait(10)
    raw_sample = encode_payload(_joint_state(0), source="flood", robot="bench", seq=0)
    # the joint values an agent has in hand (from its physics); the layer's work is what follows
    angles = [[0.1 * k + 1e-6 * i for k in range(6)] for i in range(1000)]
    for i in range(n):
        if mode == "layer":  # a validated payload made and encoded per message, as an agent's publish does
            pub.put(encode_payload(JointState(q=angles[i % 1000], t_sim=i * 0.002), source="flood", robot="bench",
                                   seq=i))
        else:
            pub.put(raw_sample)
    time.sleep(0.5)
    pub.undeclare()
    s.close()


def _round_trips(ep: str, n: int, warmup: int) -> dict[str, np.ndarray]:
    """Raw and layer round trips, interleaved one for one, through the same echo process."""
    ctx = mp.get_context("spawn")
    ready, stop = ctx.Event(), ctx.Event()
    echo = ctx.Process(target=_echo, args=(ep, ready, stop), daemon=True)
    echo.start()
    s = _client(ep)
    q: "queue.Queue[bytes]" = queue.Queue()
    sub = s.declare_subscriber("bench/pong/**", lambda smp: q.put(smp.payload.to_bytes()))
    pub = s.declare_publisher("bench/ping")
    ready.wait(30)
    time.sleep(0.3)
    rtts: dict[str, list[float]] = {"raw": [], "layer": []}
    # the raw message has the size of the layer's (a one-byte mode tag, then the same bytes)
    raw_sample = b"R" + encode_payload(_joint_state(0), source="bench", robot="bench", seq=0)[1:]
    try:
        for i in range(n + warmup):
            for mode in (("raw", "layer") if i % 2 else ("layer", "raw")):
                t0 = time.perf_counter()
                if mode == "layer":
                    pub.put(encode_payload(_joint_state(i), source="bench", robot="bench", seq=i))
                    decode(q.get(timeout=5))
                else:
                    pub.put(raw_sample)
                    q.get(timeout=5)
                if i >= warmup:
                    rtts[mode].append(time.perf_counter() - t0)
    finally:
        stop.set()
        echo.join(5)
        sub.undeclare()
        pub.undeclare()
        s.close()
    return {k: np.array(v) for k, v in rtts.items()}


def _throughput(ep: str, mode: str, n: int) -> float:
    ctx = mp.get_context("spawn")
    ready, go = ctx.Event(), ctx.Event()
    src = ctx.Process(target=_flood, args=(ep, mode, n, ready, go), daemon=True)
    src.start()
    s = _client(ep)
    got = {"n": 0, "t0": None, "t1": None}

    def on(smp: zenoh.Sample) -> None:
        raw = smp.payload.to_bytes()
        if mode == "layer":
            decode(raw)  # validation in the callback thread, as the agents' subscribe() does
        now = time.perf_counter()
        if got["t0"] is None:
            got["t0"] = now
        got["n"] += 1
        got["t1"] = now

    sub = s.declare_subscriber("bench/flood", on)
    ready.wait(30)
    time.sleep(0.3)
    go.set()
    deadline = time.time() + 60
    while got["n"] < n and time.time() < deadline:
        time.sleep(0.05)
        if src.exitcode is not None and got["t1"] is not None and time.perf_counter() - got["t1"] > 1.0:
            break
    src.join(10)
    sub.undeclare()
    s.close()
    if got["n"] < 2:
        return 0.0
    return (got["n"] - 1) / (got["t1"] - got["t0"])


def bench_blackboard(*, n: int = 3000, warmup: int = 300, flood: int = 50_000) -> dict[str, Any]:
    """Run the round-trip and throughput measurements, raw and layer, with a router in this process."""
    port = free_port()
    ep = f"tcp/127.0.0.1:{port}"
    router = zenoh.open(zenoh_config(ZenohConfig(listen=[ep]), role="router"))
    try:
        out: dict[str, Any] = {"message_bytes": len(encode_payload(_joint_state(1), source="bench",
                                                                   robot="bench", seq=1))}
        rts = _round_trips(ep, n, warmup)
        # throughput runs alternate raw and layer, three of each, and report each mode's median: one run is
        # under a second, so the machine's moment would otherwise decide the ratio
        tps: dict[str, list[float]] = {"raw": [], "layer": []}
        for _ in range(3):
            for mode in ("raw", "layer"):
                tps[mode].append(_throughput(ep, mode, flood))
        for mode in ("raw", "layer"):
            rt = rts[mode] * 1e3
            out[mode] = {
                "rtt_p50_ms": float(np.percentile(rt, 50)),
                "rtt_p99_ms": float(np.percentile(rt, 99)),
                "rtt_mean_ms": float(rt.mean()),
                "throughput_msg_s": float(np.median(tps[mode])),
                "throughput_runs_msg_s": [round(x) for x in tps[mode]],
                "n_round_trips": int(len(rt)),
            }
        out["p50_overhead_ratio"] = out["layer"]["rtt_p50_ms"] / out["raw"]["rtt_p50_ms"]
        return out
    finally:
        router.close()
