"""The paper's figures, from what the robot stored in long-term memory.

- Figure 13: the knowledge models of 0–9 (original ISOMAP of each demonstration's ink);
- Figure 14: the motion models (the modified ISOMAP's latent trajectory, time in colour, start dot green);
- Figure 15: the labelled behaviour models (each model regenerated, GP → W Φ(z) → forward kinematics,
  with the label the robot gave it);
- Figure 17 is the page itself (the actuator renders it).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

__all__ = ["behaviour_picture", "decode_png", "grid", "paper_figures", "write_png"]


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
        "fig14_motion_models": write_png(grid(m_tiles, title="Motion models (modified ISOMAP latent, start green)"),
                                         out_dir / "fig14_motion_models.png"),
        "fig15_behaviour_models": write_png(grid(b_tiles, title="Labelled behaviour models (GP -> W Phi -> FK)"),
                                            out_dir / "fig15_behaviour_models.png"),
    }
    return out
