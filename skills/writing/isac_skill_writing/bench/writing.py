"""``isac bench writing``: teach, learn, label, command, write, through a running group, and measure.

For each digit (stratified by label, seeded, writers the templates never saw): a fresh group-wide page, the
digit is taught through the arm, learned and labelled by the group; then "write <word>" is said and the arm
writes it. Measured: (a) the ink against the teacher's path, both placed at the same origin and size
(symmetric nearest-point RMS and Hausdorff distance; coverage, the share of his path within 0.5 mm of ink,
and precision, the share of ink within 0.5 mm of his path; pen lifts inside planned strokes and planned
strokes left without ink, on the actuator's clock); (b) ink between strokes: written length farther than 1.5 mm from every
teacher stroke; (c) whether the project's recogniser reads the ink back as the commanded digit;
(d) command-to-first-setpoint latency; (e) writing time against the demonstration's.
"""

from __future__ import annotations

import queue
import tempfile
import time
import uuid
from pathlib import Path
from typing import Any

import numpy as np

from isac_handwriting.ink import nearest_mm, resample_strokes, stroke_lifts

__all__ = ["bench_writing", "ink_metrics", "stroke_lifts"]

WORDS = ("zero", "one", "two", "three", "four", "five", "six", "seven", "eight", "nine")


def ink_metrics(ink: list[np.ndarray], teacher: list[np.ndarray],
                teacher_moves: list[np.ndarray] | None = None, *, near_mm: float = 0.5) -> dict[str, float]:
    """Compare written ink and the teacher's pen-down strokes (both page mm), aligned at their ink's
    bounding-box centre (the same origin; both are the commanded size).

    Measured both ways, since a distance from the ink to the path says nothing of ink that is missing:
    ``coverage`` is the share of the teacher's path (every 0.2 mm) within ``near_mm`` of ink, ``precision``
    the share of ink within ``near_mm`` of his path; ``rms_mm`` and ``hausdorff_mm`` are symmetric.

    ``between_mm`` is the written length (mm) lying on the teacher's pen-up moves between strokes
    (``teacher_moves``, x-y paths): ink nearer such a move than any stroke, and more than 1 mm off every
    stroke. It is 0 for a one-stroke digit.
    """
    A = resample_strokes(ink)
    B = resample_strokes(teacher)
    if len(A) < 2 or len(B) < 2:
        nan = float("nan")
        return {"rms_mm": nan, "between_mm": nan, "height_mm": nan, "coverage": 0.0 if len(B) >= 2 else nan,
                "precision": nan, "hausdorff_mm": nan}
    ca = 0.5 * (A.min(0) + A.max(0))
    cb = 0.5 * (B.min(0) + B.max(0))
    A = A - ca + cb
    # then a robust translation fit (the median of each ink point's offset to the path, a few rounds): a
    # stray dot or a missing stroke moves a bounding box, and would misplace all the rest of the ink with it
    from scipy.spatial import cKDTree

    tree = cKDTree(B)
    for _ in range(8):
        _, idx = tree.query(A)
        shift = np.median(B[idx] - A, axis=0)
        A = A + shift
        if np.hypot(*shift) < 1e-3:
            break
    da, db = nearest_mm(A, B), nearest_mm(B, A)
    rms = float(np.sqrt(0.5 * (np.mean(da**2) + np.mean(db**2))))
    # both ways, as a reader sees it: the teacher's path that has ink on it, the ink that lies on his path
    two_sided = {"coverage": float(np.mean(db <= near_mm)), "precision": float(np.mean(da <= near_mm)),
                 "hausdorff_mm": float(max(da.max(), db.max()))}
    between = 0.0
    moves = [m for m in (teacher_moves or []) if len(m) >= 2]
    if moves:
        M = resample_strokes(moves)
        dm = nearest_mm(A, M)
        between = float(np.sum((dm < da) & (da > 1.0)) * 0.2)
    return {"rms_mm": rms, "between_mm": between, "height_mm": float(np.ptp(B[:, 1])), **two_sided}


def ink_while_pen_up_mm(ink: list[np.ndarray], starts: list[float], rate_hz: float, plan_t: np.ndarray,
                       plan_pen: np.ndarray, t0: float, tol_s: float = 0.02) -> float:
    """Written length (mm) drawn while the plan had the pen lifted: ink between strokes.

    Each ink point's time is its stroke's start plus its index over the ink rate; a segment counts when both
    its ends fall in a pen-up stretch of the plan, farther than ``tol_s`` from a pen change (the pen's own
    touch-down and lift-off take a sample or two)."""
    pen = np.asarray(plan_pen, bool)
    t_plan = np.asarray(plan_t, float) + t0
    change = t_plan[np.flatnonzero(np.diff(pen.astype(int))) + 1]

    def up(t: float) -> bool:
        i = int(np.clip(np.searchsorted(t_plan, t), 0, len(pen) - 1))
        near = change.size and np.min(np.abs(change - t)) <= tol_s
        return (not pen[i]) and not near

    total = 0.0
    for s, t_start in zip(ink, starts):
        s = np.asarray(s, float)
        ts = t_start + np.arange(len(s)) / rate_hz
        flags = [up(t) for t in ts]
        for k in range(len(s) - 1):
            if flags[k] and flags[k + 1]:
                total += float(np.linalg.norm(s[k + 1] - s[k]))
    return total


def _plan_strokes(tip_world: np.ndarray, pen: np.ndarray, page: dict[str, Any]) -> list[np.ndarray]:
    """The plan's pen-down strokes in page mm (x, y), from its tool-tip path in the world and the page's
    placement as the page observer states it (the transform the skill plans with)."""
    from isac_handwriting.strokes import runs

    o, R = np.asarray(page["origin"]), np.asarray(page["rotation"])
    xy = ((np.asarray(tip_world, float) - o) @ R * 1000.0)[:, :2]
    return [xy[a:b] for a, b in runs(np.asarray(pen, bool)) if b - a >= 2]


def _teacher_moves(path: Any) -> list[np.ndarray]:
    """The teacher's pen-up moves BETWEEN strokes (not the approach and retreat), x-y page mm."""
    pd = np.asarray(path.pen_down, bool)
    idx = np.flatnonzero(pd)
    if not len(idx):
        return []
    inner = np.zeros_like(pd)
    inner[idx[0]:idx[-1] + 1] = True
    from isac_handwriting.strokes import runs

    return [path.xyz_page_mm[a:b, :2] for a, b in runs(inner & ~pd)]


def timed_command(g: Any, sp: "queue.Queue", ev: "queue.Queue", text: str, *, timeout: float,
                  wait_done: bool = True, on_event: Any = None) -> tuple[str, float | None, dict[str, Any] | None]:
    """Say ``text`` to the group (a new request id) and time it: ``(request id, seconds to the first setpoint on
    ``sp`` or None, the data of its ``response`` event from ``ev`` or None)``, waiting for the response unless
    ``wait_done`` is False (then only for the first setpoint). ``on_event(payload)`` sees every other event."""
    from isac_arch.messages import TextCommand

    rid = uuid.uuid4().hex[:10]
    t0 = time.perf_counter()
    g.inject("percept/text", TextCommand(text=text, request_id=rid))
    first: float | None = None
    resp: dict[str, Any] | None = None
    deadline = time.time() + timeout
    while time.time() < deadline and resp is None and (wait_done or first is None):
        if first is None:
            try:
                sp.get(timeout=0.001)
                first = time.perf_counter() - t0
            except queue.Empty:
                pass
        try:
            m = ev.get(timeout=0.002)
        except queue.Empty:
            continue
        p = m.payload
        if getattr(p, "request_id", None) == rid and getattr(p, "name", None) == "response":
            resp = p.data
        elif on_event is not None:
            on_event(p)
    return rid, first, resp


def bench_writing(data: str | Path | None = None, *, limit: int = 20, seed: int = 0,
                  progress: bool = True, pacing: str = "fast",
                  overrides: dict[str, Any] | None = None, body: str | None = None) -> dict[str, Any]:
    """Teach, learn and write ``limit`` digits of writers the templates never saw, through a whole group driving
    ``body`` (an installed body's name; None: the default body); ``overrides`` are config settings for that group
    (``{"agents.actuator.params.setpoint_timeout_s": 0.1}``)."""
    from isac_arch.body import load_body
    from isac_arch.cli.arm import teach
    from isac_arch.messages import Control
    from isac_arch.testing import running_group
    from isac_handwriting.strokes import load_characters, teacher_path

    from isac_handwriting.bench import progress_bar
    from isac_handwriting.strokes import stratified
    from isac_skill_writing.skill import WritingSkill
    from isac_handwriting.teaching import reach_centre_mm

    from isac_handwriting.reading.picture import picture_of, train_picture_reader

    spec = load_body(body)
    at = reach_centre_mm(spec)  # where the group's teacher lays a demonstration
    skill = WritingSkill({"use_tesseract": False}, body=spec)
    tw = set(skill.recogniser.template_.template_writers)
    # a second reader, of the page's picture only, trained on other writers than the ones written here
    try:
        reader, reader_info = train_picture_reader()
    except FileNotFoundError as exc:
        reader, reader_info = None, {"skipped": str(exc)}
    digits = [d for d in load_characters(data) if d.writer not in tw]
    sample = stratified(digits, limit, seed)
    rows: list[dict[str, Any]] = []
    with tempfile.TemporaryDirectory() as tmp, running_group(
            Path(tmp), overrides={"agents.actuator.params.pacing": pacing, "body": spec.name,
                                  **(overrides or {})}) as g:
        ev = g.listen("event/**")
        placement = g.request("actuator.query", "state").data["observers"]["page"]  # constant: the page's frame
        sp = g.listen("cmd/actuator")
        with progress_bar("teach, learn, write", len(sample), progress) as advance:
            for d in sample:
                row: dict[str, Any] = {"id": d.id, "writer": d.writer, "label": d.label}
                rows.append(row)
                try:
                    out = teach(g.bb, d.label, {"record": d.to_record()})
                except Exception as exc:
                    row["error"] = f"teaching: {exc}"
                    # as a person would after an emergency stop: reset the arm, go on with the next digit
                    g.inject(g.key("cmd.control", agent="actuator"), Control(command="reset"))
                    continue
                row["learned_label"] = out.get("label")
                if out.get("label") != d.label:
                    # the group labelled it otherwise (or not at all): tell it, as a person would
                    if out.get("model"):
                        g.cli("memory", "relabel", out["model"], d.label)
                        row["relabelled"] = True
                _page(g, "clear")
                while not sp.empty():
                    sp.get_nowait()
                stalls0 = g.request("actuator.query", "state").data.get("stalls", 0)
                holds: list[str] = []

                def held(p: Any) -> None:
                    if getattr(p, "name", None) == "arm_held":  # a stall: no setpoint came in time
                        holds.append(f"{p.data.get('reason')} at t_sim {p.data.get('t_sim', 0.0):.3f}")

                _, first, resp = timed_command(g, sp, ev, f"write {WORDS[int(d.label)]}", timeout=120.0,
                                               on_event=held)
                if resp is None:
                    row["error"] = "no response within 120 s"
                    continue
                row["response"] = resp.get("text")
                row["latency_s"] = first
                row["arm_held"] = len(holds)
                if holds:
                    row["held"] = holds
                # setpoints late: the arm went on along the plan's open-loop trajectory (realtime pacing)
                row["stalls"] = g.request("actuator.query", "state").data.get("stalls", 0) - stalls0
                if not resp.get("ok"):
                    row["error"] = resp.get("text")
                    if "emergency stop" in str(resp.get("text")):  # as a person would: reset, go on
                        g.inject(g.key("cmd.control", agent="actuator"), Control(command="reset"))
                    continue
                res = resp["results"][0]
                # where the command's latency went: the executive's stages, then the hand-over to the first setpoint
                st = {k.removesuffix("_s"): 1e3 * float(v) for k, v in (res.get("timing") or {}).items()}
                if st and first is not None:
                    st["parse_and_hand_over"] = 1e3 * first - sum(st.values())
                row["stages_ms"] = st
                page = _page(g, "read")
                ink = [np.asarray(s, float) for s in page["strokes"]]
                path = teacher_path(d, at=at)
                teacher = path.strokes_mm()
                teacher = [np.asarray(s, float)[:, :2] for s in teacher]
                m_ = ink_metrics(ink, teacher, _teacher_moves(path))
                row.update(m_)
                row["off_path_mm"] = row.pop("between_mm")  # ink near the teacher's moves, far from his strokes
                plan = g.request("wms.query", "get", {"key": "plan", "arrays": True})
                times = page
                if plan.ok and res.get("t_sim_from") is not None:
                    pa = {k: v.to_numpy() for k, v in plan.arrays.items()}
                    row["between_mm"] = ink_while_pen_up_mm(ink, times["starts"], times["rate_hz"], pa["t"],
                                                            pa["tool_contact"], float(res["t_sim_from"]))
                    pen = np.asarray(pa["tool_contact"], bool)
                    # a touch the plan did not ask for (the pen bouncing as it lands) is an extra stroke of ink
                    row["strokes_planned"] = int((np.diff(np.r_[0, pen.astype(np.int8)]) == 1).sum())
                    row["strokes_written"] = len(ink)
                    lf = stroke_lifts(times["starts"], [len(s) for s in ink], times["rate_hz"], pa["t"],
                                      pa["tool_contact"], float(res["t_sim_from"]))
                    row["lifts_inside_strokes"], row["strokes_missing"] = lf["lifts_inside"], lf["missing"]
                    # where the shape error comes from: the plan (the learned model) against the teacher, and
                    # the ink against the plan (the tracking and the pen on the paper)
                    planned = _plan_strokes(pa["tip"], pen, placement)
                    if planned:
                        mp = ink_metrics(planned, teacher)
                        mi = ink_metrics(ink, planned)
                        row["plan_vs_teacher"] = {k: mp[k] for k in ("coverage", "precision", "rms_mm", "hausdorff_mm")}
                        row["ink_vs_plan"] = {k: mi[k] for k in ("coverage", "precision", "rms_mm", "hausdorff_mm")}
                else:
                    row["between_mm"] = float("nan")
                row["read"] = skill.read_ink(ink)[0]
                if reader is not None:  # the page's picture, and the teacher's demonstration drawn the same way
                    row["read_picture"] = str(reader.predict([picture_of(ink)])[0])
                    row["demo_read_picture"] = str(reader.predict([picture_of(teacher)])[0])
                # writing time of the digit (its planned pen-down span) against the demonstration's
                row["tracking_rms_mm"] = res.get("tracking_rms_mm")
                pd = path.pen_down
                tt = path.t[pd]
                row["demo_ink_s"] = float(tt[-1] - tt[0]) if len(tt) else float("nan")
                row["written_ink_s"] = _ink_span(g, ink)
                row["time_ratio"] = row["written_ink_s"] / row["demo_ink_s"] if row["demo_ink_s"] else float("nan")
                advance()
    ok = [r for r in rows if "error" not in r]
    lat = [r["latency_s"] * 1e3 for r in ok if r.get("latency_s") is not None]

    def pct(v: list[float], q: float) -> float:
        return float(np.percentile(v, q)) if v else float("nan")

    rms = [r["rms_mm"] for r in ok]
    agg = {
        "rms_mm_median": pct(rms, 50), "rms_mm_p90": pct(rms, 90), "rms_mm_max": max(rms) if rms else float("nan"),
        "rms_share_median": pct([r["rms_mm"] / r["height_mm"] for r in ok], 50),
        "ink_between_strokes_mm_max": max((r["between_mm"] for r in ok), default=float("nan")),
        "ink_between_strokes_mm_median": pct([r["between_mm"] for r in ok], 50),
        "ink_off_teacher_path_mm_max": max((r["off_path_mm"] for r in ok), default=float("nan")),
        # every commanded digit counts: one the rehearsal refused (nothing written) is not read back
        "read_back": sum(r.get("read") == r["label"] for r in rows) / max(len(rows), 1),
        "read_back_of_written": sum(r["read"] == r["label"] for r in ok) / max(len(ok), 1),
        # the writing's own fidelity, apart from recognition: the ink reads as the robot read the demonstration
        # (a digit misread when learned and relabelled by the bench is written as taught and read as learned)
        "read_as_learned": sum(r.get("read") is not None and r.get("read") == r.get("learned_label")
                               for r in rows) / max(len(rows), 1),
        "refused_by_rehearsal": sum("rehearsal" in str(r.get("error", "")) for r in rows),
        "latency_ms_p50": pct(lat, 50), "latency_ms_p99": pct(lat, 99),
        "latency_stages_ms_median": {k: pct([r["stages_ms"][k] for r in ok if k in r.get("stages_ms", {})], 50)
                                     for k in dict.fromkeys(k for r in ok for k in r.get("stages_ms", {}))},
        "time_ratio_median": pct([r["time_ratio"] for r in ok], 50),
        "time_ratio_range": [min((r["time_ratio"] for r in ok), default=float("nan")),
                             max((r["time_ratio"] for r in ok), default=float("nan"))],
        "n_written": len(ok),
        "extra_touches": sum(max(0, r["strokes_written"] - r["strokes_planned"]) for r in ok if "strokes_written" in r),
        "digits_with_extra_touches": sum(r.get("strokes_written", 0) > r.get("strokes_planned", 0) for r in ok),
        # two-sided, as a reader sees the page (issue 13): missing ink costs coverage, stray ink precision
        "coverage_median": pct([r["coverage"] for r in ok], 50),
        "coverage_min": min((r["coverage"] for r in ok), default=float("nan")),
        "precision_median": pct([r["precision"] for r in ok], 50),
        "precision_min": min((r["precision"] for r in ok), default=float("nan")),
        "hausdorff_mm_median": pct([r["hausdorff_mm"] for r in ok], 50),
        "hausdorff_mm_max": max((r["hausdorff_mm"] for r in ok), default=float("nan")),
        "lifts_inside_strokes": sum(r.get("lifts_inside_strokes", 0) for r in ok),
        "digits_with_lifts": sum(r.get("lifts_inside_strokes", 0) > 0 for r in ok),
        "strokes_missing": sum(r.get("strokes_missing", 0) for r in ok),
        # the actuator dropped a trajectory's feed-forward because no setpoint came in time (a stalled loop)
        "arm_held": sum(r.get("arm_held", 0) for r in ok),
        "stalls": sum(r.get("stalls", 0) for r in ok),
        "picture_reader": reader_info,
        "read_back_picture": (sum(r.get("read_picture") == r["label"] for r in rows) / max(len(rows), 1)
                              if reader is not None else float("nan")),
        "demo_read_picture": (sum(r.get("demo_read_picture") == r["label"] for r in rows if "demo_read_picture" in r)
                              / max(sum("demo_read_picture" in r for r in rows), 1) if reader is not None
                              else float("nan")),
        # the page's picture read as the teacher's own demonstration is read by the same reader: digits whose
        # ink and demonstration the reader reads alike, and the ink's accuracy over the demonstration's
        "picture_read_as_demo": (sum(r.get("read_picture") == r.get("demo_read_picture") for r in rows
                                     if "demo_read_picture" in r) / max(sum("demo_read_picture" in r for r in rows), 1)
                                 if reader is not None else float("nan")),
        "plan_vs_teacher_coverage_median": pct([r["plan_vs_teacher"]["coverage"] for r in ok
                                                if "plan_vs_teacher" in r], 50),
        "ink_vs_plan_coverage_median": pct([r["ink_vs_plan"]["coverage"] for r in ok if "ink_vs_plan" in r], 50),
        "plan_vs_teacher_rms_mm_median": pct([r["plan_vs_teacher"]["rms_mm"] for r in ok
                                              if "plan_vs_teacher" in r], 50),
        "ink_vs_plan_rms_mm_median": pct([r["ink_vs_plan"]["rms_mm"] for r in ok if "ink_vs_plan" in r], 50),
    }
    return {"n": len(rows), "pacing": pacing, "aggregate": agg, "rows": rows}


def _page(g: Any, op: str, args: dict[str, Any] | None = None) -> dict[str, Any]:
    """An operation of the page observer, through the actuator."""
    r = g.request("actuator.query", "observe", {"observer": "page", "op": op, "args": args or {}})
    if not r.ok:
        raise RuntimeError(f"page {op}: {r.error}")
    return r.data


def _ink_span(g: Any, ink: list[np.ndarray]) -> float:
    """Seconds from the first ink to the last: the actuator stamps each stroke's start; ink is at 100 Hz."""
    st = _page(g, "read")
    starts, rate = st["starts"], st["rate_hz"]
    if not starts:
        return float("nan")
    return float(starts[-1] + (len(ink[-1]) - 1) / rate - starts[0])
