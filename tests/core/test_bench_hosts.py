"""isac bench hosts' judgement (issue 29), on results of its own form: each goal met or missed from the numbers it
prints; a machine without network namespaces gives one line. The bench itself runs in `isac bench all`."""

from __future__ import annotations

from isac_arch.bench.hosts import rows
from isac_arch.bench.registry import core_benchmarks, missed


def _cut(**kw):
    c = {"answered_ok": False, "answer": "did not finish", "answer_s": 3.4, "moving_at_cut": True, "hold_s": 0.5,
         "unasked_motion_rad": 0.0, "rejoin_s": 2.0, "ltm_before": 9, "ltm_lost": 0}
    return {**c, **kw}


def _restart(**kw):
    return {"brain_up_s": 8.0, "rejoin_s": 1.4, "arm_restarts": 0, "ltm_lost": 0, "next": {"ok": True}, **kw}


def _result(cuts, rate=1.0, measures=({"coverage": 0.995, "precision": 1.0},) * 3, restarts=(_restart(),) * 3):
    cmd = {"ok": True, "text": "done", "first_setpoint_ms": 600.0, "rate_share": rate, "wall_s": 1.3, "sim_s": 1.3}
    cmds = [{**cmd, "measures": m} for m in measures]
    taught = {"item": "1", "result": "model_learned", "label": "1"}
    return {"runs": {"0": {"commands": cmds, "taught": taught},
                     "20": {"commands": cmds, "taught": taught, "cuts": cuts, "after_cuts": cmd,
                            "router_restarts": list(restarts)}},
            "measures_goals": {"coverage": 0.99, "precision": 0.99}}


def test_the_goals_are_judged_from_the_figures():
    by = {r.figure: r for r in rows(_result([_cut()] * 10))}
    assert by["cuts answered within 5 s (ok:false while moving)"].met
    assert by["largest unasked motion once held"].met and by["acknowledged LTM entries lost"].met
    assert by["rejoined within 10 s of the link's return"].met and by["20 ms: control rate on the arm host (min of "
                                                                       "the commands)"].met
    assert missed(rows(_result([_cut()] * 10))) == []
    # the teacher's measures, judged on their medians at each delay: one command of three below the goal passes,
    # two do not; a command not measured (no ink read, say) is not counted, and none measured is a miss
    assert by["20 ms: coverage median of the commands (the teacher's measure)"].value == "99.5% (3 measured, min 99.5%)"
    low = [{"coverage": 0.9, "precision": 1.0}, {"coverage": 0.995, "precision": 1.0}, {"coverage": 1.0, "precision": 1.0}]
    assert missed(rows(_result([_cut()] * 10, measures=low))) == []
    worse = {r.figure for r in missed(rows(_result([_cut()] * 10, measures=[low[0], low[0], low[2]])))}
    assert worse == {f"{d} ms: coverage median of the commands (the teacher's measure)" for d in (0, 20)}
    # the router's host stopped and started again: every time, the arm host's supervisor seen again by the brain's
    # ps, no restart, nothing lost, the next command done
    restarted = "the router's host stopped and started again: the arm host rejoined (its supervisor seen again), no " \
                "restart, no LTM entry lost, the next command done"
    assert by[restarted].met and by[restarted].value.startswith("3/3 (rejoined 1.4 s at most")
    for bad_one in (_restart(rejoin_s=None), _restart(arm_restarts=1), _restart(ltm_lost=2),
                    _restart(next={"ok": False})):
        again = {r.figure: r for r in rows(_result([_cut()] * 10, restarts=[_restart(), bad_one, _restart()]))}
        assert not again[restarted].met and again[restarted].value.startswith("2/3")
    gone = {r.figure for r in missed(rows({**_result([_cut()] * 10), "measures_unavailable": "digits",
                                            "measures_goals": {}}))}
    assert gone == {"0 ms: the teacher's measures", "20 ms: the teacher's measures"}
    none = {r.figure for r in missed(rows(_result([_cut()] * 10, measures=[{}] * 3)))}
    assert len(none) == 4 and all("median of the commands" in f for f in none)
    # a cut answered ok:true while the arm moved, too late, with motion after it held, a slow rejoin, a lost entry
    bad = rows(_result([_cut(answered_ok=True)] + [_cut(answer_s=5.5), _cut(unasked_motion_rad=2e-3),
                                                    _cut(rejoin_s=None), _cut(ltm_lost=1)] + [_cut()] * 5, rate=0.9))
    names = {r.figure for r in missed(bad)}
    assert {"cuts answered within 5 s (ok:false while moving)", "largest unasked motion once held",
            "rejoined within 10 s of the link's return", "acknowledged LTM entries lost",
            "0 ms: control rate on the arm host (min of the commands)"} <= names
    # a cut that came after the command was done is answered as it was (ok), and counts as answered
    assert by["cuts answered within 5 s (ok:false while moving)"].value.startswith("10/10")
    late = {r.figure: r for r in rows(_result([_cut(answered_ok=True, moving_at_cut=False)] + [_cut()] * 9))}
    assert late["cuts answered within 5 s (ok:false while moving)"].met


def test_without_namespaces_one_line_and_registered():
    assert [(r.figure, r.value) for r in rows({"skipped": "test hosts need root"})] == [
        ("skipped", "test hosts need root")]
    assert "hosts" in [b.name for b in core_benchmarks()]
