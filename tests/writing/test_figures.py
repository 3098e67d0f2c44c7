"""The figures a reader reads: Fig. 14 with axes, a demonstration over its reproduction, the bench plots'
labels and legends (issue 27). Each checks what the picture says, through matplotlib's own axes."""

from __future__ import annotations

from functools import lru_cache

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from isac_handwriting.figures import motion_figure, reproduction_figure  # noqa: E402
from isac_handwriting.models import MotionModel  # noqa: E402
from isac_handwriting.models._demo_data import sim_demonstration  # noqa: E402

from digit_data import held_out_records  # noqa: E402


@lru_cache(maxsize=1)
def _learned():
    out = []
    for d in held_out_records(2, step=7):
        t, theta, pen, _ = sim_demonstration(d)
        out.append((d["label"], t, theta, pen, MotionModel.learn(t, theta)))
    return out


def _stored(label, mm):
    p, a = mm.to_state()
    return {"taught": label, "found": label, "info": {"label": label, "meta": {"motion": p}},
            "arrays": {f"mm.{k}": v for k, v in a.items()}}


def test_fig14_plots_each_latent_component_against_time_in_the_unit_square():
    models = [_stored(lab, mm) for lab, _, _, _, mm in _learned()]
    fig = motion_figure(models)
    shown = [ax for ax in fig.axes if ax.get_visible()]
    assert len(shown) == len(models)
    for ax, (_, t, _, _, mm) in zip(shown, _learned()):
        assert ax.get_ylim() == pytest.approx((-0.05, 1.05))  # the unit square the model keeps them in
        lines = ax.get_lines()
        # x1, x2 against the demonstration's time (from 0), then the GP mean of each
        assert np.allclose(lines[0].get_xdata(), t - t[0]) and np.allclose(lines[0].get_ydata(), mm.x_[:, 0])
        assert np.allclose(lines[2].get_ydata(), mm.x_[:, 1])
        assert np.allclose(lines[1].get_ydata(), mm.latent(t)[:, 0])
    assert shown[0].get_ylabel().startswith("latent component") and shown[0].get_xlabel() == "time (s)"
    assert {t.get_text() for t in fig.legends[0].get_texts()} >= {"$x_1$ (modified ISOMAP)", "GP mean"}


def test_reproduction_figure_shows_taught_and_written_joints_and_ink():
    from isac_arch.body import kinematics as kin
    from isac_arch.body import load_body

    label, t, theta, pen, mm = _learned()[0]
    body = load_body()
    pm = kin.build_model(body)
    pd = pm.createData()
    q = mm.reconstruct(t)
    tip = np.array([kin.tool_position(pm, pd, x) for x in q])
    page = {"origin": tip.mean(0).tolist(), "rotation": np.eye(3).tolist()}
    ink = (tip[pen] - tip.mean(0)) * 1000.0
    episode = {"theta": np.c_[theta, t + 3.0], "contact": pen}
    execution = {"t": t - t[0], "q": q, "tip": tip, "tool_contact": pen, "ink_0": ink[:, :2]}
    fig = reproduction_figure(episode, execution, page, title=f"digit {label}")
    aj, ap = fig.axes
    n = theta.shape[1]
    assert aj.get_xlabel() == "time (s)" and "deg" in aj.get_ylabel()
    legend = [x.get_text() for x in aj.get_legend().get_texts()]
    assert legend[:n] == list(body.joints)[:n] and {"taught (episode)", "written (plan)"} <= set(legend)
    # taught joints from the episode's time 0, written from the plan's
    assert np.allclose(aj.get_lines()[0].get_xdata(), t - t[0])
    assert np.allclose(aj.get_lines()[0].get_ydata(), np.degrees(theta[:, 0]))
    assert ap.get_xlabel() == "page x (mm)" and ap.get_ylabel() == "page y (mm)"
    assert {"teacher's pen path (taught joints, FK)", "ink the robot wrote"} <= {
        x.get_text() for x in ap.get_legend().get_texts()}
    # the teacher's path is moved onto the ink: the regenerated path lies on it (a few tenths of a mm)
    teacher = np.vstack([ln.get_xydata() for ln in ap.get_lines()[:-1]])
    ink_xy = ap.get_lines()[-1].get_xydata()
    d = np.sqrt(((teacher[:, None] - ink_xy[None]) ** 2).sum(-1)).min(1)
    assert np.median(d) < 1.0


def test_writing_rms_says_whose_bar_is_which_and_what_the_lines_are():
    from isac_skill_writing.bench.specs import _writing_plots

    rows = [{"label": lab, "writer": w, "rms_mm": 0.2 + 0.01 * i, "read": lab if i != 3 else "7"}
            for i, (w, lab) in enumerate((w, lab) for w in ("apb/a", "syn/b") for lab in "0123456789")]
    ax = _writing_plots({"rows": rows})["writing_rms"].axes[0]
    ticks = [x.get_text() for x in ax.get_xticklabels()]
    assert len(ticks) == 20 and len(set(ticks)) == 20  # no digit twice without its writer
    assert "0  apb/a" in ticks and "0  syn/b" in ticks
    assert ax.get_xlabel() and ax.get_ylabel()
    assert {x.get_text() for x in ax.get_legend().get_texts()} == {
        "read back as commanded", "read back otherwise", "median", "goal: median ≤ 0.5 mm"}


def test_every_bench_plot_has_labelled_axes():
    """Each plotting function of the writing skill's benches, on a small result of the shape its bench gives."""
    from isac_skill_writing.bench import specs

    results = {
        "_teaching_plots": {"rows": [{"rms_fk_mm": v} for v in (0.1, 0.2, 0.3)]},
        "_labelling_plots": {"confusion": {"counts": np.eye(3, dtype=int).tolist(), "cols": list("012"),
                                           "rows": list("012")},
                             "reliability": {"edges": [0, 0.5, 1], "count": [2, 3], "accuracy": [0.5, 1.0],
                                             "ece": 0.1}},
        "_learning_plots": {"100": {k: 0.01 for k in ("spatial_isomap_k10", "sk_isomap_k10", "temporal_isomap",
                                                      "sk_temporal_isomap", "gp", "sk_gp")},
                            "300": {k: 0.02 for k in ("spatial_isomap_k10", "sk_isomap_k10", "temporal_isomap",
                                                      "sk_temporal_isomap", "gp", "sk_gp")}},
        "_writing_plots": {"rows": [{"label": "1", "writer": "w", "rms_mm": 0.3}]},
    }
    for name, r in results.items():
        for fig in getattr(specs, name)(r).values():
            for ax in fig.axes:
                assert ax.get_xlabel() and ax.get_ylabel(), (name, ax.get_title())
                if len([ln for ln in ax.get_lines() if not ln.get_label().startswith("_")]) > 1:
                    assert ax.get_legend() is not None, name


def test_footprint_plot_has_labelled_axes():
    from isac_arch.bench.footprint import plots

    r = {"processes": [{"name": "router", "cpu_pct": 0.5, "pss_mb": 40.0}, {"name": "ltm", "cpu_pct": 0.2,
                                                                            "pss_mb": 60.0}],
         "total_cpu_pct": 0.7, "total_pss_mb": 100.0}
    a, b = plots(r)["footprint"].axes
    assert a.get_xlabel() and a.get_ylabel() and b.get_xlabel()  # b shares a's y axis: the processes
