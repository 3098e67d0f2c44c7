"""The paper's figures, from what the robot stored in long-term memory.

- Figure 13: the knowledge models of 0–9 (original ISOMAP of each demonstration's ink);
- Figure 14: the motion models, as the paper draws them: each latent component of the modified ISOMAP (in the
  unit square the model keeps it in, ``mm.x``) against the demonstration's time (``mm.t``), beside the GP mean the
  arm is driven from;
- Figure 15: the labelled behaviour models (each model regenerated, GP → W Φ(z) → forward kinematics,
  with the label the robot gave it);
- Figure 17 is the page itself (the actuator renders it);
- :func:`reproduction_figure`: a demonstration over its reproduction, in joint space (each joint angle against
  time, taught and written) and on the page (the teacher's pen path and the ink), from the episode and the
  execution stored in long-term memory.

The figures with axes are drawn with matplotlib (the ``bench`` extra of isac-arch); without it
:func:`paper_figures` falls back to the tiles of the pictures the skill stored with each model (no axes).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

__all__ = ["behaviour_picture", "decode_png", "grid", "motion_figure", "paper_figures", "reproduction_figure",
           "save_figure", "write_png"]


def write_png(img: np.ndarray, path: str | Path) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(p), img):
        raise OSError(f"could not write {p}")
    return p


def _as_bgr(img: np.ndarray) -> np.ndarray:
    return cv2.cvtColor(img, cv2.COLOR_GRAY2BGR) if img.ndim == 2 else img


def grid(tiles: list[tuple[np.ndarray, str]], *, cols: int = 5, tile: int = 180, title: str = "") -> np.ndarray:
    """Tiles (image, caption) on a white sheet, ``cols`` a row, with a title on top."""
    rows = (len(tiles) + cols - 1) // cols
    cap_h, top = 26, 40 if title else 8
    W = cols * tile + (cols + 1) * 8
    H = top + rows * (tile + cap_h) + (rows + 1) * 8
    out = np.full((H, W, 3), 255, np.uint8)
    if title:
        cv2.putText(out, title, (10, 28), cv2.FONT_HERSHEY_SIMPLEX, 0.7, (30, 30, 30), 2, cv2.LINE_AA)
    for k, (img, cap) in enumerate(tiles):
        r, c = divmod(k, cols)
        x = 8 + c * (tile + 8)
        y = top + 8 + r * (tile + cap_h + 8)
        im = cv2.resize(_as_bgr(img), (tile, tile), interpolation=cv2.INTER_AREA)
        out[y:y + tile, x:x + tile] = im
        cv2.rectangle(out, (x, y), (x + tile - 1, y + tile - 1), (200, 200, 200), 1)
        cv2.putText(out, cap, (x + 2, y + tile + 18), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (30, 30, 30), 1, cv2.LINE_AA)
    return out


def behaviour_picture(xyz: np.ndarray, pen: np.ndarray, label: str | None, size: int = 180) -> np.ndarray:
    """A regenerated behaviour model: its pen path (page mm) drawn, pen-up moves dotted, label in a corner."""
    img = np.full((size, size, 3), 255, np.uint8)
    p = np.asarray(xyz, float)[:, :2]
    lo, hi = p.min(0), p.max(0)
    s = (size - 30) / max(float((hi - lo).max()), 1e-9)
    c = 0.5 * (lo + hi)
    px = np.c_[size / 2 + (p[:, 0] - c[0]) * s, size / 2 - (p[:, 1] - c[1]) * s].astype(np.int32)
    for i in range(len(px) - 1):
        if pen[i] and pen[i + 1]:
            cv2.line(img, tuple(map(int, px[i])), tuple(map(int, px[i + 1])), (40, 40, 40), 2, cv2.LINE_AA)
        elif i % 3 == 0:
            cv2.circle(img, tuple(map(int, px[i])), 1, (170, 170, 220), -1)
    cv2.putText(img, "?" if label is None else label, (6, 24), cv2.FONT_HERSHEY_SIMPLEX, 0.8, (0, 0, 200), 2,
                cv2.LINE_AA)
    return img


def decode_png(arr: np.ndarray) -> np.ndarray:
    img = cv2.imdecode(np.asarray(arr, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        raise ValueError("not a PNG")
    return img


def _pyplot() -> Any:
    """matplotlib's pyplot on the file backend, or None where matplotlib is not installed."""
    try:
        import matplotlib
    except ImportError:
        return None
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: str | Path, dpi: int = 110) -> Path:
    """Write a matplotlib figure to ``path`` (PNG) and close it."""
    import matplotlib.pyplot as plt

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return p


def motion_figure(models: list[dict[str, Any]], cols: int = 5) -> Any:
    """The paper's Figure 14: each model's latent components x1, x2 against time (a matplotlib figure).

    ``models``: each ``{"taught", "arrays"}`` (``found`` optional), its arrays those of a stored behaviour model:
    ``mm.x`` (N, 2) the modified ISOMAP's embedding in the unit square, ``mm.t`` (N,) s, and the motion model
    the GP mean is computed from (``mm.*``, with ``info["meta"]["motion"]``; left out when absent)."""
    plt = _pyplot()
    if plt is None:
        raise ImportError("motion_figure needs matplotlib (pip install 'isac-arch[bench]')")
    rows = max(1, (len(models) + cols - 1) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(2.6 * cols, 2.3 * rows + 0.6), sharey=True, squeeze=False)
    for ax in axes.flat[len(models):]:
        ax.set_visible(False)
    for ax, m in zip(axes.flat, models):
        a = m["arrays"]
        t, x = np.asarray(a["mm.t"], float), np.asarray(a["mm.x"], float)
        t = t - t[0]
        mean = _latent_mean(m)
        for k, colour in enumerate(("tab:blue", "tab:orange")):
            ax.plot(t, x[:, k], color=colour, lw=1.6, label=f"$x_{k + 1}$ (modified ISOMAP)")
            if mean is not None:
                ax.plot(t, mean[:, k], color="k", lw=0.8, ls="--", label="GP mean" if k == 0 else None)
        found = m.get("found", m.get("info", {}).get("label"))
        ax.set_title(f"taught {m['taught']}" + ("" if "found" not in m else
                                                f" -> {found if found is not None else '?'}"), fontsize=9)
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlim(0, max(float(t[-1]), 1e-3))
        ax.grid(True, alpha=0.3)
        ax.tick_params(labelsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("time (s)", fontsize=8)
    for ax in axes[:, 0]:
        ax.set_ylabel("latent component\n(unit square)", fontsize=8)
    handles, labels = axes.flat[0].get_legend_handles_labels()
    order = sorted(range(len(labels)), key=lambda i: labels[i] == "GP mean")  # x1, x2, then the GP mean
    fig.legend([handles[i] for i in order], [labels[i] for i in order], loc="upper right", ncol=3, fontsize=8, frameon=False)
    fig.suptitle("Motion models: the modified ISOMAP's latent components against time", x=0.01, ha="left",
                 fontsize=11)
    fig.tight_layout(rect=(0, 0, 1, 0.95))
    return fig


def _latent_mean(m: dict[str, Any]) -> np.ndarray | None:
    """The GP mean of a stored model's latent trajectory at its own time stamps (None without its motion params)."""
    params = (m.get("info") or {}).get("meta", {}).get("motion")
    if not params:
        return None
    from .models import MotionModel

    mm = MotionModel.from_state(params, {k[3:]: v for k, v in m["arrays"].items() if k.startswith("mm.")})
    return mm.latent(np.asarray(m["arrays"]["mm.t"], float))


def _page_mm(world_m: np.ndarray, page: dict[str, Any]) -> np.ndarray:
    """World points (N, 3) m to page mm (N, 3), with the page frame of the actuator's state."""
    o, R = np.asarray(page["origin"], float), np.asarray(page["rotation"], float)
    return (np.asarray(world_m, float) - o) @ R * 1000.0


def _runs(mask: np.ndarray) -> list[slice]:
    """The runs of True in a boolean array, as slices."""
    d = np.diff(np.r_[0, np.asarray(mask, np.int8), 0])
    return [slice(a, b) for a, b in zip(np.flatnonzero(d == 1), np.flatnonzero(d == -1))]


def reproduction_figure(episode: dict[str, np.ndarray], execution: dict[str, np.ndarray], page: dict[str, Any], *,
                        body: Any = None, title: str = "") -> Any:
    """A demonstration over its reproduction (a matplotlib figure of two panels).

    Left, joint space: each joint angle against time, as taught (the episode's ``theta``: joint angles, time in
    its last column) and as written (the execution's plan ``q`` at its ``t``). Right, on the page: the teacher's
    pen path (forward kinematics of the taught joints, where the pen touched: the episode's ``contact``) moved to
    where the robot wrote (its pen-down centre on the plan's), and the ink the pen left (``ink_*``, page mm).
    ``page`` is the page observer's status in the actuator's state (``origin``, ``rotation``); ``body`` the body
    that was taught and wrote (a :class:`~isac_arch.body.BodySpec` or an installed body's name; default the
    default body): its joint names and its forward kinematics."""
    from isac_arch.body import kinematics as kin
    from isac_arch.body import load_body

    plt = _pyplot()
    if plt is None:
        raise ImportError("reproduction_figure needs matplotlib (pip install 'isac-arch[bench]')")
    raw = np.asarray(episode["theta"], float)
    t_demo, q_demo = raw[:, -1] - raw[0, -1], raw[:, :-1]
    contact = np.asarray(episode["contact"], bool)
    t_exec, q_exec = np.asarray(execution["t"], float), np.asarray(execution["q"], float)
    n = min(q_demo.shape[1], q_exec.shape[1])
    body = body if hasattr(body, "joints") else load_body(body)
    names = list(body.joints)[:n]
    fig, (aj, ap) = plt.subplots(1, 2, figsize=(12, 4.6), gridspec_kw={"width_ratios": [1.5, 1]})
    colours = plt.get_cmap("tab10")
    for j in range(n):
        aj.plot(t_demo, np.degrees(q_demo[:, j]), color=colours(j), lw=1.8, label=names[j])
        aj.plot(t_exec - t_exec[0], np.degrees(q_exec[:, j]), color=colours(j), lw=1.0, ls="--")
    aj.plot([], [], color="0.3", lw=1.8, label="taught (episode)")
    aj.plot([], [], color="0.3", lw=1.0, ls="--", label="written (plan)")
    aj.set_xlabel("time (s)")
    aj.set_ylabel("joint angle (deg)")
    aj.set_title("Joint space: taught vs written")
    aj.grid(True, alpha=0.3)
    aj.legend(fontsize=7, ncol=2, loc="best")
    # the teacher's pen path on the page, from the taught joints
    pm = kin.build_model(body)
    pd = pm.createData()
    teacher = _page_mm(np.array([kin.tool_position(pm, pd, q) for q in q_demo]), page)
    ink = [np.asarray(execution[k], float) for k in sorted((k for k in execution if k.startswith("ink_")),
                                                            key=lambda k: int(k[4:]))]
    ink = [s for s in ink if len(s)]
    tool = np.asarray(execution.get("tool_contact", np.ones(len(t_exec))), bool)
    plan = _page_mm(np.asarray(execution["tip"], float), page) if "tip" in execution else None
    where = plan[tool, :2] if plan is not None and tool.any() else (np.vstack(ink)[:, :2] if ink else None)
    shift = np.zeros(2)
    if where is not None and contact.any():
        shift = 0.5 * (where.min(0) + where.max(0)) - 0.5 * (teacher[contact, :2].min(0) + teacher[contact, :2].max(0))
    for k, sl in enumerate(_runs(contact)):
        p = teacher[sl, :2] + shift
        ap.plot(p[:, 0], p[:, 1], color="tab:blue", lw=4, alpha=0.35, solid_capstyle="round",
                label="teacher's pen path (taught joints, FK)" if k == 0 else None)
    for k, s in enumerate(ink):
        ap.plot(s[:, 0], s[:, 1], color="k", lw=1.2, label="ink the robot wrote" if k == 0 else None)
    ap.set_aspect("equal", adjustable="datalim")
    ap.set_xlabel("page x (mm)")
    ap.set_ylabel("page y (mm)")
    ap.set_title("On the page: the teacher's strokes vs the ink")
    ap.grid(True, alpha=0.3)
    ap.legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout()
    return fig


def paper_figures(models: list[dict[str, Any]], page: dict[str, Any], out_dir: Path) -> dict[str, Path]:
    """Figures 13–15 from stored behaviour models (each ``{"taught", "info", "arrays"}``)."""
    from isac_arch.skills import StoredModel

    from .skill import HandwritingSkill

    sk = HandwritingSkill()
    k_tiles, m_tiles, b_tiles = [], [], []
    for m in models:
        info, arrays = m["info"], m["arrays"]
        found = m.get("found", info["label"])
        cap = f"taught {m['taught']} -> {found if found is not None else '?'}"
        k_tiles.append((decode_png(arrays["png_knowledge"]), cap))
        m_tiles.append((decode_png(arrays["png_motion"]), f"motion model {m['taught']}"))
        sm = StoredModel(info["id"], info["label"], info["meta"],
                         {k: v for k, v in arrays.items() if not k.startswith("png_")})
        _, _, xyz, pen = sk.reconstruct_page_path(sm, page)
        b_tiles.append((behaviour_picture(xyz, pen, info["label"]), f"{info['id']}"))
    out = {
        "fig13_knowledge_models": write_png(grid(k_tiles, title="Knowledge models (original ISOMAP of the ink)"),
                                            out_dir / "fig13_knowledge_models.png"),
        "fig14_motion_models": (save_figure(motion_figure(models), out_dir / "fig14_motion_models.png")
                                if _pyplot() is not None else
                                write_png(grid(m_tiles, title="Motion models (modified ISOMAP latent, start green)"),
                                          out_dir / "fig14_motion_models.png")),
        "fig15_behaviour_models": write_png(grid(b_tiles, title="Labelled behaviour models (GP -> W Phi -> FK)"),
                                            out_dir / "fig15_behaviour_models.png"),
    }
    return out
