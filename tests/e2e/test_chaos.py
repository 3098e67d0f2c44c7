"""Faults during work, on a real group: kill -9 of agents while teaching and writing, and a flood.

A bounded, seeded slice of ``isac bench chaos`` (the benchmark runs every agent at every moment and judges
the time goals; here nothing is timed: every task must be answered at all, nothing may move after its
answer, nothing may be left stuck, nothing acknowledged may be lost, and the flooded actuator keeps its
memory and its reactive stop).
"""

from isac_arch.bench.chaos import bench_chaos


def test_kills_during_work_are_answered_and_leave_nothing_stuck_or_moving():
    r = bench_chaos(pairs=[("routine", "writing"), ("actuator", "writing"), ("executive", "writing"),
                           ("encoder", "teaching"), ("actuator", "teaching")], flood_s=3.0, floods=1, seed=3)
    kills = [k for k in r["kills"] if not k.get("killed_after_answer")]
    assert kills, r["kills"]
    for k in kills:
        assert "error" not in k, k
        assert k["answer_s"] is not None, f"no answer after killing {k['agent']} while {k['moment']}: {k}"
        assert k["restarted"], k
        assert not k["stuck"], k
        assert k["moved_after_answer_rad"] <= 1e-3, k  # the arm holds still once the task is answered
    # a kill of the routine loop or the arm during writing is never answered as a success
    for k in kills:
        if k["moment"] == "writing" and k["agent"] in ("routine", "actuator"):
            assert k["answer"] != "ok", k
    assert r["acknowledged_entries"] >= 2 and r["lost_entries"] == [], r
    f = r["flood"]
    assert f["messages_sent"] > 0 and f["rss_growth_mb"] <= 50.0, f
    assert f["control_rate_hz"] > 0, f  # the control loop ran on during the flood
