"""``isac bench record``: recording the blackboard to MCAP at the full sensor rate (issue 15).

A group of the actuator (realtime pacing: 500 Hz control, one ``sensor/joint_state`` and one ``sensor/force``
sample a step) and the encoder (100 Hz percepts) runs while :class:`isac_arch.record.Recorder` records every key
for ``seconds``, after as long a window without it. Measured: the rate each stream was recorded at, the samples lost (a step of a stream's
``t_sim`` larger than its own: the actuator numbers every step), the write thread's CPU (its overhead, per
message and as a share of one core), the recorder process's CPU, the file's size, and the arm's real-time
factor while it is recorded against the window before (the simulation clock's advance over the wall clock's: a
recorder that slowed the publishers, whose congestion control waits for slow subscribers, would show here; the
machine's own load shows in both).
"""

from __future__ import annotations

import tempfile
import time
from pathlib import Path
from typing import Any

from ..blackboard import Blackboard
from ..record import Recorder, read_summary
from ..testing import running_group
from .table import Row, at_least, at_most

__all__ = ["bench_record", "rows"]


def bench_record(seconds: float = 20.0, workdir: str | None = None) -> dict[str, Any]:
    with tempfile.TemporaryDirectory(dir=workdir) as tmp:
        tmp_path = Path(tmp)
        with running_group(tmp_path / "g", agents=["actuator", "encoder"],
                           overrides={"agents.actuator.params.pacing": "realtime"}) as g:
            hz = float(g.cfg.agents["actuator"].rate_hz or 500.0)
            bb = Blackboard.connect(g.cfg, source="bench-record", role="client")
            try:
                # the arm's pace without a recorder first: the machine's own load sets it, not the recorder.
                # The streams are demanded meanwhile, as the recorder will demand them: both windows run the arm
                # at its full control and publishing rate (undemanded, a resting arm steps in batches)
                wants = [bb.want("sensor.joint_state"), bb.want("sensor.force")]
                time.sleep(0.5)  # the actuator hears the demand and wakes
                b0, wb0 = g.request("actuator.query", "state").data, time.monotonic()
                time.sleep(seconds)
                b1, wb1 = g.request("actuator.query", "state").data, time.monotonic()
                st0 = g.request("actuator.query", "state").data
                w0 = time.monotonic()
                cpu0 = time.process_time()
                rec = Recorder(bb, tmp_path / "bench.mcap", [f"isac/{g.cfg.robot}/**"]).start()
                for w in wants:  # the recorder holds its own demand from here
                    w.release()
                time.sleep(seconds)
                out = rec.stop(robot=g.cfg.robot)
                cpu = time.process_time() - cpu0
                wall = time.monotonic() - w0
                st1 = g.request("actuator.query", "state").data
            finally:
                bb.close()
            summary = read_summary(tmp_path / "bench.mcap")
    key = f"isac/{g.cfg.robot}/sensor/joint_state"
    n = out["keys"].get(key, 0)
    t_sim = (st1.get("t_sim", 0.0) - st0.get("t_sim", 0.0))
    rtf_before = (b1["t_sim"] - b0["t_sim"]) / (wb1 - wb0)
    rtf = t_sim / wall if wall else None
    return {
        "real_time_factor_without": rtf_before,
        "pace_with_over_without": rtf / rtf_before if rtf and rtf_before else None,
        "actuator_hz": hz * rtf if rtf else None,
        "seconds": out["seconds"],
        "control_hz": hz,
        "messages": out["messages"],
        "by_key": out["keys"],
        "joint_state_recorded_hz": n / out["seconds"] if out["seconds"] else None,
        "lost": out["lost"],
        "lost_by_key": out["lost_by_key"],
        "invalid": out["invalid"],
        "write_thread_cpu_s": out["write_thread_cpu_s"],
        "write_thread_us_per_message": 1e6 * out["write_thread_cpu_s"] / out["messages"] if out["messages"] else None,
        "write_thread_core_share": out["write_thread_cpu_s"] / out["seconds"] if out["seconds"] else None,
        "process_core_share": cpu / wall,
        "max_backlog": out["max_backlog"],
        "file_bytes": out["file_bytes"],
        "file_kB_per_s": out["file_bytes"] / 1e3 / out["seconds"] if out["seconds"] else None,
        "received_kB_per_s": out["bytes_received"] / 1e3 / out["seconds"] if out["seconds"] else None,
        "channels": len(summary["channels"]),
        "real_time_factor": rtf,
    }


def rows(r: dict[str, Any]) -> list[Row]:
    hz = r["control_hz"]
    rec_hz = r["joint_state_recorded_hz"]
    share = rec_hz / r["actuator_hz"] if rec_hz and r["actuator_hz"] else None
    return [
        Row("recorded", f"{r['messages']:,} messages on {r['channels']} channels in {r['seconds']:.1f} s"),
        Row("the arm's pace without / with the recorder (real-time factor)",
            f"{r['real_time_factor_without']:.3f} / {r['real_time_factor']:.3f}"),
        Row("  with over without", f"{r['pace_with_over_without']:.3f}", "≥ 0.95",
            at_least(r["pace_with_over_without"], 0.95)),
        Row("sensor/joint_state recorded / published",
            f"{rec_hz:.1f} / {r['actuator_hz']:.1f} Hz (nominal {hz:g})" if share else "-", "≥ 99 %",
            at_least(share, 0.99)),
        Row("sensor samples lost (t_sim gaps)", f"{r['lost']}", "0", r["lost"] == 0),
        Row("write thread CPU per message", f"{r['write_thread_us_per_message']:.1f} µs"
            if r["write_thread_us_per_message"] else "-"),
        Row("write thread CPU, share of one core", f"{r['write_thread_core_share']:.1%}"
            if r["write_thread_core_share"] is not None else "-", "≤ 25 %",
            at_most(r["write_thread_core_share"], 0.25)),
        Row("recorder process CPU (Zenoh's threads + write thread)", f"{r['process_core_share']:.1%} of a core"),
        Row("largest backlog before the write thread", f"{r['max_backlog']:,} messages"),
        Row("file", f"{r['file_bytes'] / 1e6:.2f} MB ({r['file_kB_per_s']:.0f} kB/s; received "
                    f"{r['received_kB_per_s']:.0f} kB/s)"),
    ]
