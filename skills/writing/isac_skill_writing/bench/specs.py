"""The writing skill's benchmarks for ``isac bench all`` (entry points ``isac_arch.benchmark_specs``)."""

from __future__ import annotations

from typing import Any

from isac_arch.bench.registry import Benchmark, Row, at_least, at_most

__all__ = ["BENCHMARKS"]


def _teaching(**kw: Any) -> dict[str, Any]:
    from isac_skill_writing.bench.teaching import bench_teaching

    return bench_teaching(**kw)


def _teaching_rows(r: dict[str, Any]) -> list[Row]:
    a, g = r["aggregate"], r["goals"]  # the goals of isac_skill_writing.bench.teaching.GOALS, judged there
    return [
        Row("digits taught", f"{a['n_digits']}"),
        Row("teacher path vs FK of recorded joints (pen down), mean RMS", f"{a['rms_fk_mm']:.3f} mm "
            f"(worst {a['worst_rms_fk_mm']:.3f})", "≤ 0.5 mm", g["rms_fk_mm"]["met"]),
        Row("recorded contact agrees with the teacher's pen", f"{a['contact_agreement']:.2%} "
            f"(worst {a['worst_contact_agreement']:.2%})", "≥ 99 %", g["contact_agreement"]["met"]),
        Row("ink vs teacher strokes, mean RMS", f"{a['rms_ink_mm']:.3f} mm (worst {a['worst_rms_ink_mm']:.3f})",
            "≤ 0.5 mm", g["rms_ink_mm"]["met"]),
        Row("real-time factor, rendering off", f"{a['rtf']:.1f} (min {a['min_rtf']:.1f})", "≥ 20", g["rtf"]["met"]),
        *([Row("mean pressing force while in contact", f"{a['mean_force_n']:.2f} N")] if "mean_force_n" in a else []),
        *([Row("bare mj_step of the same arm, same run (home, teach mode, no teacher's hand)",
               f"{a['bare_steps_per_s']:,.0f} steps/s, real-time factor {a['rtf_bare']:.1f}"),
           Row("teaching real-time factor / bare mj_step's (issue #26)",
               f"{a['rtf_share']:.1%} ({a['rtf_all']:.1f} / {a['rtf_bare']:.1f}; per CPU s {a['rtf_share_cpu']:.1%})",
               "≥ 25 %", g["rtf_share"]["met"])] if "rtf_share" in a else []),
    ]


def _teaching_plots(r: dict[str, Any]) -> dict[str, Any]:
    import matplotlib.pyplot as plt

    rows = r.get("rows")
    if not rows:
        return {}
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.hist([x["rms_fk_mm"] for x in rows], bins=15, color="0.4")
    ax.axvline(0.5, color="r", lw=1, label="goal 0.5 mm")
    ax.set_xlabel("teacher path vs FK of recorded joints, RMS mm")
    ax.set_ylabel("digits")
    ax.legend()
    return {"teaching_rms": fig}


def _labelling(**kw: Any) -> dict[str, Any]:
    from isac_skill_writing.bench.labelling import bench_labelling

    return bench_labelling(**kw)


def _labelling_rows(r: dict[str, Any]) -> list[Row]:
    g = r["judged"]  # the goals of isac_skill_writing.bench.labelling.GOALS (issue 14), judged there
    pc = r["per_class_accuracy"]
    worst = min(pc, key=lambda k: pc[k]) if pc else "-"
    return [
        Row("digits taught / learned", f"{r['n']} / {r['n_learned']} ({r['writers']} writers; drawn by "
            f"{r.get('draw', 'label')})"),
        Row("combined recogniser: labelled and right", f"{r['accuracy_combined']:.1%}", "≥ 98 %",
            g["accuracy_combined"]["met"]),
        Row("every class", f"{r['min_class_accuracy']:.1%} (worst: {worst})", "≥ 95 %", g["min_class_accuracy"]["met"]),
        Row("one of each digit, all ten right (∏ per-class accuracy)", f"{r['p_all_ten']:.1%}", "≥ 80 %",
            g["p_all_ten"]["met"]),
        Row("left unlabelled (a label asked for)", f"{r['unlabelled']:.1%}", "≤ 2 %", g["unlabelled"]["met"]),
        Row("at 0 % abstention (best guess always taken)", f"{r['accuracy_best_guess']:.1%}", "≥ 97.5 %",
            g["accuracy_best_guess"]["met"]),
        Row("right among labelled", f"{r['accuracy_labelled']:.1%}"),
        Row("combined, mean over writers / the largest writer's share",
            f"{r['accuracy_combined_writer_mean']:.1%} / {r['largest_writer_share']:.1%} ({r['largest_writer']})"),
        Row("digit reader alone", f"{r['accuracy_reader']:.1%}"),
        Row("template recogniser alone", f"{r['accuracy_template']:.1%}"),
        Row("picture network alone", "-" if r.get("accuracy_cnn") is None else f"{r['accuracy_cnn']:.1%}"),
        Row("Tesseract alone (the paper's)", "not run (--no-tesseract)" if r.get("accuracy_tesseract") is None
            else f"{r['accuracy_tesseract']:.1%}"),
        Row("Tesseract consulted / its vote decisive",
            f"{r['tesseract_consulted']:.1%} / {r['tesseract_decisive']:.1%} "
            f"({r['tesseract_decisive_right']} right, {r['tesseract_decisive_wrong']} wrong)"),
        Row("calibration: expected calibration error", f"{r['reliability']['ece']:.3f}"),
        # not one of issue 14's recognition goals (`isac bench learning` times the stages), kept judged as before
        Row("median learning time", f"{r['median_learning_ms']:.0f} ms", "≤ 100 ms",
            at_most(r["median_learning_ms"], 100)),
        Row("median labelling time", f"{r['median_labelling_ms']:.0f} ms", "≤ 100 ms", g["median_labelling_ms"]["met"]),
    ]


def _labelling_plots(r: dict[str, Any]) -> dict[str, Any]:
    import matplotlib.pyplot as plt
    import numpy as np

    if "confusion" not in r:
        return {}
    c = np.asarray(r["confusion"]["counts"])
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    ax.imshow(c, cmap="Blues")
    ax.set_xticks(range(c.shape[1]), r["confusion"]["cols"], rotation=45)
    ax.set_yticks(range(c.shape[0]), r["confusion"]["rows"])
    for i in range(c.shape[0]):
        for j in range(c.shape[1]):
            if c[i, j]:
                ax.text(j, i, str(c[i, j]), ha="center", va="center", fontsize=8)
    ax.set_xlabel("label found")
    ax.set_ylabel("digit taught")
    ax.set_title("Labelling through the arm (combined recogniser)")
    plots = {"labelling_confusion": fig}
    rel = r.get("reliability")
    if rel:
        fig2, ax2 = plt.subplots(figsize=(4.5, 4.5))
        e = np.asarray(rel["edges"])
        n = np.asarray(rel["count"])
        mid = (e[:-1] + e[1:]) / 2
        ax2.plot([0, 1], [0, 1], color="0.6", lw=1, label="calibrated")
        ax2.bar(mid[n > 0], np.asarray(rel["accuracy"])[n > 0], width=np.diff(e)[n > 0] * 0.9, color="0.35",
                label="accuracy in bin")
        for x, a, k in zip(mid[n > 0], np.asarray(rel["accuracy"])[n > 0], n[n > 0]):
            ax2.text(x, min(a + 0.02, 0.97), str(k), ha="center", fontsize=7)
        ax2.set_xlabel("combined confidence")
        ax2.set_ylabel("share right")
        ax2.set_title(f"Reliability (ECE {rel['ece']:.3f}; counts above bars)")
        ax2.legend(loc="upper left")
        plots["labelling_reliability"] = fig2
    return plots


def _learning(**kw: Any) -> dict[str, Any]:
    from isac_handwriting.bench.learning import bench_learning

    r = bench_learning(**kw)
    return {str(k): v for k, v in r.items()}


def _learning_rows(r: dict[str, Any]) -> list[Row]:
    # equal work on both sides (see isac_handwriting.bench.learning.bench_learning), quality beside each time
    rows = []
    if "demonstrations" in r:
        d = r["demonstrations"]
        rows.append(Row(f"{d['n']} real demonstrations (N {d['n_samples_min']}-{d['n_samples_max']}): "
                        "knowledge + motion model, median", f"{d['median_s'] * 1e3:.1f} ms "
                        f"(max {d['max_s'] * 1e3:.1f})", "≤ 100 ms", at_most(d["median_s"], 0.1)))
    for n in sorted(int(k) for k in r if k.isdigit()):
        x = r[str(n)]
        judged_n = n in (300, 1000)
        rows.append(Row(f"N = {n}: ours, all stages", f"{x['total'] * 1e3:.1f} ms"
                        + (f" (CPU {x['total_cpu'] * 1e3:.1f} ms)" if "total_cpu" in x else ""),
                        *(("≤ 100 ms", at_most(x["total"], 0.1)) if n == 300 else ())))
        if "sk_pca" not in x:
            continue
        rows.append(Row(f"N = {n}: spatial, complete graph (no shortest paths): ours / PCA / Isomap(k=N-1)",
                        f"{x['spatial_isomap'] * 1e3:.1f} / {x['sk_pca'] * 1e3:.1f} / "
                        f"{x['sk_isomap_complete'] * 1e3:.1f} ms; pen {x['spatial_mm']:.2f} / {x['sk_pca_mm']:.2f} mm"))
        for key, label, ours, theirs, q1, q2 in (
                ("speedup_spatial_k10", "spatial, k = 10", "spatial_isomap_k10", "sk_isomap_k10", "spatial_k10_mm",
                 "sk_k10_mm"),
                ("speedup_temporal", "temporal band graph (s = 5)", "temporal_isomap", "sk_temporal_isomap", None, None),
                ("speedup_gp", "GP (same samples, same starts)", "gp", "sk_gp", "gp_mm", "sk_gp_mm")):
            quality = f"; pen {x[q1]:.2f} / {x[q2]:.2f} mm" if q1 else ""
            cpu = f"; CPU {x[key + '_cpu']:.1f}x" if key + "_cpu" in x else ""  # waiting for a core not counted
            rows.append(Row(f"N = {n}: {label}: ours / scikit-learn",
                            f"{x[ours] * 1e3:.1f} / {x[theirs] * 1e3:.1f} ms ({x[key]:.1f}x{cpu}){quality}",
                            *(("≥ 10x", at_least(x[key], 10.0)) if judged_n else ())))
    return rows


def _learning_plots(r: dict[str, Any]) -> dict[str, Any]:
    import matplotlib.pyplot as plt

    Ns = sorted(int(k) for k in r if k.isdigit())
    if not Ns:
        return {}
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for ours, theirs, label in (("spatial_isomap_k10", "sk_isomap_k10", "spatial ISOMAP, k = 10"),
                                ("temporal_isomap", "sk_temporal_isomap", "temporal ISOMAP"),
                                ("gp", "sk_gp", "GP")):
        line, = ax.loglog(Ns, [r[str(n)][ours] for n in Ns], "o-", label=f"{label}: isac-arch")
        ax.loglog(Ns, [r[str(n)][theirs] for n in Ns], "s--", color=line.get_color(), label=f"{label}: scikit-learn")
    ax.set_xlabel("samples N")
    ax.set_ylabel("seconds")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title("Learning time against N (equal work)")
    return {"learning_vs_N": fig}


def _scale(**kw: Any) -> dict[str, Any]:
    from isac_skill_writing.bench.scale import run

    return run(**kw)


def _scale_rows(r: dict[str, Any]) -> list[Row]:
    from isac_skill_writing.bench.scale import rows

    return rows(r)


def _writing(**kw: Any) -> dict[str, Any]:
    from isac_skill_writing.bench.writing import bench_writing

    return bench_writing(**kw)


def _writing_rows(r: dict[str, Any]) -> list[Row]:
    a = r["aggregate"]
    return [
        Row("digits commanded / written", f"{r['n']} / {a['n_written']}"),
        Row("ink vs teacher symmetric RMS (median, p90)", f"{a['rms_mm_median']:.2f} mm, {a['rms_mm_p90']:.2f} mm "
            f"({a['rms_share_median']:.1%} of height)", "median ≤ 0.5 mm", at_most(a["rms_mm_median"], 0.5)),
        Row("ink between strokes (max, median per digit)",
            f"{a['ink_between_strokes_mm_max']:.1f} mm, {a['ink_between_strokes_mm_median']:.1f} mm", "max ≤ 0.5 mm",
            at_most(a["ink_between_strokes_mm_max"], 0.5)),
        Row("read back as commanded (of all commanded)", f"{a['read_back']:.1%} ({a['read_back_of_written']:.1%} of "
            f"those written; {a['refused_by_rehearsal']} refused by rehearsal)", "≥ 99 %",
            at_least(a["read_back"], 0.99)),
        Row("read back from the page picture by a second reader (of all commanded)",
            f"{a['read_back_picture']:.1%} (the teachers' demonstrations: {a['demo_read_picture']:.1%})"
            if a.get("picture_reader") and "skipped" not in a["picture_reader"] else
            f"- ({(a.get('picture_reader') or {}).get('skipped', 'not measured')})"),
        Row("read back as the robot read the demonstration (of all commanded)",
            f"{a['read_as_learned']:.1%}" if "read_as_learned" in a else "-"),
        Row("pen touches beyond the planned strokes (bounces): total, digits",
            f"{a['extra_touches']}, {a['digits_with_extra_touches']}" if "extra_touches" in a else "-", "0",
            at_most(a.get("extra_touches"), 0)),
        # issue 13's two-sided measures and goals
        Row("coverage: teacher's path within 0.5 mm of ink (median, min)",
            f"{a['coverage_median']:.1%}, {a['coverage_min']:.1%}" if "coverage_median" in a else "-", "median ≥ 99 %",
            at_least(a.get("coverage_median"), 0.99)),
        Row("precision: ink within 0.5 mm of the teacher's path (median, min)",
            f"{a['precision_median']:.1%}, {a['precision_min']:.1%}" if "precision_median" in a else "-",
            "median ≥ 99 %", at_least(a.get("precision_median"), 0.99)),
        Row("symmetric Hausdorff distance (median, max)",
            f"{a['hausdorff_mm_median']:.2f} mm, {a['hausdorff_mm_max']:.2f} mm" if "hausdorff_mm_median" in a else "-"),
        Row("coverage of the plan vs the teacher, of the ink vs the plan (medians)",
            f"{a['plan_vs_teacher_coverage_median']:.1%}, {a['ink_vs_plan_coverage_median']:.1%}"
            if "plan_vs_teacher_coverage_median" in a else "-"),
        Row("pen lifts inside planned strokes: total, digits; planned strokes with no ink",
            f"{a['lifts_inside_strokes']}, {a['digits_with_lifts']}; {a['strokes_missing']}"
            if "lifts_inside_strokes" in a else "-", "0; 0",
            at_most(a.get("lifts_inside_strokes"), 0) and at_most(a.get("strokes_missing"), 0)),
        Row("page picture read back / demonstration read (second reader)",
            f"{a['read_back_picture'] / a['demo_read_picture']:.1%} (read alike: {a['picture_read_as_demo']:.1%})"
            if a.get("demo_read_picture") and "picture_read_as_demo" in a else "-", "≥ 99 %",
            at_least(a["read_back_picture"] / a["demo_read_picture"]
                     if a.get("demo_read_picture") and "read_back_picture" in a else None, 0.99)),
        Row("command → first setpoint p50 / p99", f"{a['latency_ms_p50']:.0f} / {a['latency_ms_p99']:.0f} ms",
            "p50 ≤ 250 ms", at_most(a["latency_ms_p50"], 250)),
        Row("  of which, medians (the executive's stages; the rest)",
            ", ".join(f"{k.replace('_', ' ')} {v:.0f}" for k, v in a["latency_stages_ms_median"].items()) + " ms"
            if a.get("latency_stages_ms_median") else "-"),
        Row("arm held (no setpoint in time) / went on along its reference (late setpoints)",
            f"{a['arm_held']} / {a['stalls']}" if "arm_held" in a else "-"),
        Row("writing time / demonstration (median)", f"{a['time_ratio_median']:.3f}", "within 10 %",
            at_most(abs(a["time_ratio_median"] - 1), 0.1)),
    ]


def _writing_plots(r: dict[str, Any]) -> dict[str, Any]:
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.patches import Patch

    rows = sorted((x for x in r.get("rows") or [] if "rms_mm" in x), key=lambda x: (x["label"], x.get("writer", "")))
    if not rows:
        return {}
    # one bar per digit written, each under its digit and its writer (the bench draws several writers of each
    # digit: a bare 0-9 twice did not say which bar was whose); its colour says whether it was read back
    read = ["read" not in x or x["read"] == x["label"] for x in rows]
    fig, ax = plt.subplots(figsize=(max(6.0, 0.42 * len(rows) + 1.5), 4.2))
    ax.bar(range(len(rows)), [x["rms_mm"] for x in rows], color=["0.4" if ok else "tab:red" for ok in read])
    goal = ax.axhline(0.5, color="tab:green", lw=1, ls="--")
    med = ax.axhline(float(np.median([x["rms_mm"] for x in rows])), color="tab:blue", lw=1)
    ax.set_xticks(range(len(rows)), [f"{x['label']}  {x.get('writer', '')}" for x in rows], rotation=70,
                  fontsize=7, ha="right", rotation_mode="anchor")
    ax.set_xlabel("digit commanded and the writer whose demonstration was taught")
    ax.set_ylabel("ink vs teacher, symmetric RMS (mm)")
    ax.set_title(f"Written digits against the teacher's path ({len(rows)} digits)")
    ax.legend([Patch(color="0.4"), Patch(color="tab:red"), med, goal],
              ["read back as commanded", "read back otherwise", "median", "goal: median ≤ 0.5 mm"], fontsize=8)
    return {"writing_rms": fig}


def _sessions(**kw: Any) -> dict[str, Any]:
    from isac_skill_writing.bench.sessions import bench_sessions

    return bench_sessions(**kw)


def _sessions_rows(r: dict[str, Any]) -> list[Row]:
    from isac_skill_writing.bench.sessions import rows

    return [Row(*x) for x in rows(r)]


def _sessions_plots(r: dict[str, Any]) -> dict[str, Any]:
    from isac_skill_writing.bench.sessions import plots

    return plots(r) if r.get("rows") else {}


#: the labels of the data the labelling and writing benches take (a file of other labels goes to the installed
#: bench that knows them: :func:`isac_arch.bench.registry.for_labels`)
DIGITS = frozenset("0123456789")

BENCHMARKS = [
    Benchmark("teaching", "Kinesthetic teaching through the simulated arm", _teaching, _teaching_rows,
              {"limit": 30}, issue="#4", plots=_teaching_plots),
    Benchmark("learning", "Learning stages against N, beside scikit-learn", _learning, _learning_rows,
              {"Ns": (100, 300, 1000, 3000)}, issue="#5", plots=_learning_plots),
    Benchmark("labelling", "Labelling demonstrations through the arm (unseen writers)", _labelling, _labelling_rows,
              {"limit": 100, "progress": False}, issue="#14", plots=_labelling_plots, serves="labelling",
              labels=DIGITS),
    Benchmark("writing", "Writing through the group: teach, learn, command, write", _writing, _writing_rows,
              {"limit": 20, "progress": False}, issue="#6", plots=_writing_plots, serves="writing", labels=DIGITS),
    # the shipped subset's writers of 20 digits (three, 60 demonstrations): the whole file's is `isac bench sessions`
    Benchmark("sessions", "Teaching sessions with corrections, as a person gives them (unseen writers)", _sessions,
              _sessions_rows, {"min_per_writer": 20, "progress": False}, issue="#28", plots=_sessions_plots,
              serves="sessions", labels=DIGITS),
    # its run and rows are isac_skill_writing.bench.scale's (imported when it runs: numpy only at import)
    Benchmark("scale", "Cost as the work grows: 10 to 10,000 models in memory, commands of 1 to 20 digits, "
              "1 to 4 robots", _scale, _scale_rows, {"progress": False}, issue="#26"),
]
