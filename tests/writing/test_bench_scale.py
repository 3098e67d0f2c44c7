"""``isac bench scale`` (issue 26) at small sizes: real groups, real models; its result's structure and its rows,
which judge the goals of :data:`isac_skill_writing.bench.scale.GOALS` (no timing is asserted)."""

import pytest

from isac_skill_writing.bench import specs
from isac_skill_writing.bench.scale import GOALS, bench_scale, command_for, rows


pytestmark = pytest.mark.slow  # four groups, started one after the other


def test_the_scale_bench_measures_each_part_and_its_rows_judge_the_goals():
    r = bench_scale(sizes=(3, 6), lengths=(1, 2), robots=(2,), n_real=10, reps=3, label_reps=1, command_reps=1,
                    idle_s=1.0, rate_s=1.0, write_digits=2, progress=False)
    assert r["models"]["n_real"] >= 10 - r["models"]["failed"] and r["models"]["learn_ms_p50"] > 0
    mem = r["memory"]
    assert set(mem) == {"3", "6"}
    for size, m in mem.items():
        # filled through the LTM agent to the size, when retrieved and listed
        assert m["models"] == int(size) == m["agent_list_entries"]
        assert m["memory_ls_exit"] == 0 and "labelling_errors" not in m
        assert m["entries"] >= 3 * int(size)  # a demonstration, a model and a label for each
        for k in ("store_ms_p50", "retrieval_ms_p50", "labelling_ms_p50", "memory_ls_s"):
            assert m[k] > 0
        assert m["pss_mb"]["ltm"] > 0 and m["pss_mb"]["executive"] > 0
    cmd = r["commands"]
    assert cmd["1"]["command"] == "write 1" and cmd["2"]["command"] == command_for(2) == "write 1 2"
    assert all(cmd[n]["answered_ok"] == 1 and cmd[n]["first_setpoint_ms_p50"] > 0 for n in ("1", "2"))
    rob = r["robots"]["2"]
    assert len(rob["idle_cpu_percent"]) == len(rob["rates"]) == 2 and rob["rates"][0]["control_hz"] > 0
    assert rob["written_ok"] is True

    # every goal is judged, and the rows say what was judged (the table and --check read the rows)
    assert set(r["judged"]) == set(GOALS)
    judged = [row for row in rows(r) if row.met is not None]
    assert [row.goal for row in judged] == ["≤ 2x", "≤ 2x", "≤ 250 ms", "≥ 99 %"]
    assert [row.met for row in judged] == [r["judged"][k]["met"] for k in ("retrieval_ratio", "labelling_ratio",
                                                                           "first_setpoint_ms_longest",
                                                                           "control_rate_share_most_robots")]
    # isac bench all runs it from the skill's list, with the same rows
    spec = next(b for b in specs.BENCHMARKS if b.name == "scale")
    assert spec.issue == "#26" and spec.rows(r) == rows(r)
