"""A word on a line, as a person writes it: baseline, x-height, ascenders and descenders, capitals, spacing.

The line is one of the page observer's writing lines (page mm). Its baseline is placed so that the span from
the descenders to the ascenders is centred in the line; every letter is scaled so that its ink spans its own
extent on the line (:func:`isac_skill_letters.alphabet.extent`: a small ``a`` the x-height, a ``b`` up to the
ascender, a ``g`` down to the descender, a capital the cap height) and keeps its aspect, so each letter is as
wide as it was written. A letter's gap follows each letter, a word's gap each word; a word that does not fit
after what is on the line goes to the next line whole, and on a full page to the top of a new sheet (the full
one saved before the arm moves: ``Plan.before``, ``Plan.note``).

Each letter is planned by the handwriting library's planner (:meth:`isac_handwriting.skill.HandwritingSkill.plan_labels`):
its own learned movement, the pen path's DMP, started at the letter's place, at its size and speed, with the
writer's travel, landing and pressing. The letters' plans are joined in order into one plan for the word.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from isac_arch.skills import Goal, Plan, SkillError, StoredModel

from .alphabet import ASCENDER, CAP_HEIGHT, DESCENDER, extent

if TYPE_CHECKING:
    from isac_handwriting.skill import HandwritingSkill

__all__ = ["plan_word", "word_width"]


def _letter_sizes(writer: HandwritingSkill, letters: list[str], models: list[StoredModel], page: dict[str, Any],
                  x_height: float) -> list[tuple[float, float]]:
    """Each letter's height and width on the line (mm) at ``x_height``, from its model's own ink."""
    out = []
    for ch, model in zip(letters, models):
        _, _, xyz, pen = writer.reconstruct_page_path(model, page)
        ink = xyz[pen]
        if len(ink) < 2:
            raise SkillError(f"the model of {ch!r} ({model.id}) has no ink")
        lo, hi = extent(ch)
        h_mm = (hi - lo) * x_height
        span = np.ptp(ink[:, :2], axis=0)
        out.append((h_mm, float(span[0]) * h_mm / max(float(span[1]), 1e-6)))
    return out


def word_width(sizes: list[tuple[float, float]], gap_mm: float) -> float:
    """Width of a word whose letters have these (height, width), a letter's gap between them."""
    return sum(w for _, w in sizes) + gap_mm * max(len(sizes) - 1, 0)


def plan_word(writer: HandwritingSkill, goal: Goal, letters: list[str], models: list[StoredModel],
              context: dict[str, Any], *, cap_height_mm: float, config: dict[str, Any]) -> Plan:
    """The plan that writes ``letters`` (each with its model) as one word on the page, each planned by the
    writing skill's ``writer``; ``cap_height_mm`` unless the goal says its size, the gaps of ``config``
    (``letter_gap_xh``, ``word_gap_xh``: the letters skill's)."""
    page = (context.get("observers") or {}).get("page")
    if page is None:
        raise SkillError("the actuator has no page observer: is the handwriting library installed in the group "
                         "(isac_handwriting.page:PageObserver)?")
    speed = float(goal.modifiers.get("speed", 1.0))
    cap = float(goal.modifiers.get("size_mm") or cap_height_mm)
    if not 4.0 <= cap <= 60.0:
        raise SkillError(f"a capital {cap:g} mm tall is outside what I write (4-60 mm)")
    xh = cap / CAP_HEIGHT
    gap = float(config.get("letter_gap_xh", 0.3)) * xh
    word_gap = float(config.get("word_gap_xh", 1.2)) * xh
    sizes = _letter_sizes(writer, letters, models, page, xh)
    width = word_width(sizes, gap)
    before, note = [], ""
    at = _line_for(page, width, word_gap, writer.overrun_mm)
    if at is None and any(x is not None for x in page.get("lines_ink_x_max_mm") or [page.get("ink_x_max_mm")]):
        from isac_handwriting.page import fresh_sheet, new_sheet_action

        # the page is full: the word goes to the top of a new sheet, the full one saved before the arm moves
        action, note = new_sheet_action(page)
        before, page = [action], fresh_sheet(page)
        context = {**context, "observers": {**context.get("observers", {}), "page": page}}
        at = _line_for(page, width, word_gap, writer.overrun_mm)
    if at is None:
        raise SkillError(f"'{goal.words}' ({width:.0f} mm at a {cap:g} mm cap height) is wider than a whole line "
                         "of the page: ask for it smaller")
    i, left = at
    x0, y0, x1, y1 = (float(v) for v in (page.get("lines_mm") or [page["band_mm"]])[i])
    if (y1 - y0) < (ASCENDER + DESCENDER) * xh:
        raise SkillError(f"a line is {y1 - y0:.0f} mm tall: letters with a {cap:g} mm cap height do not fit in it")
    baseline = 0.5 * (y0 + y1) - 0.5 * (ASCENDER - DESCENDER) * xh
    tip, q = np.asarray(context["tip"], float), np.asarray(context["q"], float)
    parts: list[Plan] = []
    placed: list[dict[str, Any]] = []
    for ch, model, (h_mm, _) in zip(letters, models, sizes):
        lo, hi = extent(ch)
        yc = baseline + 0.5 * (lo + hi) * xh
        # the writing skill's planner puts the ink's left edge at an empty line's start, centred on the line's
        # middle: this letter's line is the one that makes those its place
        one_line = {**page, "lines_mm": [[left, yc - 1.0, x1, yc + 1.0]], "lines_ink_x_max_mm": [None]}
        sub = {**context, "tip": tip.tolist(), "q": q.tolist(),
               "observers": {**context.get("observers", {}), "page": one_line},
               "command": {"index": 1, "goals": 2, "text": goal.words}}
        p = writer.plan_labels(Goal(goal.action, ch, {"size_mm": h_mm, "speed": speed}, f"{goal.action} {ch}"),
                               [ch], [model], sub)
        d = p.meta["digits"][0]
        rec = model.meta.get("recognised", {})
        placed.append({"label": ch, "model": model.id, "model_label": model.label,
                       "box_mm": [d["x_range_mm"][0], baseline + lo * xh, d["x_range_mm"][1], baseline + hi * xh],
                       "line": i + 1, "line_y_mm": [y0, y1], "demo_read": rec.get("best"),
                       "corrected": bool(model.meta.get("label_history")), "duration_s": d["duration_s"]})
        parts.append(p)
        left = d["x_range_mm"][1] + gap
        tip, q = p.tip[-1], p.q[-1]
    plan = _joined(parts, {"letters": placed, "word": "".join(letters), "line": i + 1, "x_height_mm": xh,
                           "cap_height_mm": cap, "baseline_mm": baseline, "new_sheet": bool(before)})
    plan.before, plan.note = before, note
    return plan


def _line_for(page: dict[str, Any], width: float, word_gap: float, overrun_mm: float) -> tuple[int, float] | None:
    """The first line of the page observer's status ``page``, from the one being written (the last with ink) on,
    where a word ``width`` mm wide fits after its ink (a word's gap after it; on an empty line, ``overrun_mm``
    past its end), and where on it the word begins (page mm, x); None when it fits on none."""
    lines = page.get("lines_mm") or [page["band_mm"]]
    ink_x = page.get("lines_ink_x_max_mm") or [page.get("ink_x_max_mm")]
    used = [i for i, x in enumerate(ink_x) if x is not None]
    for i in range(used[-1] if used else 0, len(lines)):
        x0, _, x1, _ = (float(v) for v in lines[i])
        left = x0 if ink_x[i] is None else float(ink_x[i]) + word_gap
        if left + width <= x1 or (ink_x[i] is None and left + width <= x1 + overrun_mm):
            return i, left
    return None


def _joined(parts: list[Plan], meta: dict[str, Any]) -> Plan:
    """Plans one after the other: each starts where (and as) the one before it ended, at rest above the paper."""
    ts, t0 = [], 0.0
    for p in parts:
        dt = float(p.t[1] - p.t[0]) if len(p.t) > 1 else 0.01
        ts.append(p.t + t0)
        t0 = float(ts[-1][-1]) + dt
    force = None
    if any(p.force is not None for p in parts):
        force = np.concatenate([p.force if p.force is not None else np.zeros((len(p.t), 3)) for p in parts])
    return Plan(t=np.concatenate(ts), q=np.concatenate([p.q for p in parts]),
                tip=np.concatenate([p.tip for p in parts]), tool_contact=np.concatenate([p.tool_contact for p in parts]),
                force=force, meta=meta)
