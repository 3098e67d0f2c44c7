"""Build the digit template file from NON-held-out writers.

Usage::

    python -m isac_skill_writing.build.templates \\
        --data ../shared/data/unipen-1a-dev.jsonl.gz \\
        --out skills/writing/isac_skill_writing/data/digit_templates.npz

Held-out writers (sha1(writer) % 5 == 0) are removed and their absence is checked before
anything is written; the file records every template's writer so that a benchmark can check
that its test writers are not among them. The non-held-out writers are split once more
(sha1 % 5 == 1 = "validation writers") to fit, on writers the templates and MLP have not
seen, the softmax temperature, the Tesseract confusion channel and the unlabelled threshold.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path

import numpy as np

from isac_handwriting.reading import fit_threshold
from isac_skill_writing.recognition import tess_channel_from_counts
from isac_handwriting.reading import distort
from isac_handwriting.strokes import is_held_out, load_characters, stratified
from isac_handwriting.reading import N_POINTS, path_features
from isac_handwriting.reading import MIN_INK_POINTS, ink_strokes
from isac_skill_writing.recognition._mlp import fit_mlp, mlp_arrays
from isac_skill_writing.recognition._template import DEFAULT_TEMPLATES, TemplateRecogniser

__all__ = ["build", "main", "is_validation_writer"]


def is_validation_writer(writer: str) -> bool:
    """Non-held-out writers used only to calibrate (sha1 % 5 == 1)."""
    return int(hashlib.sha1(writer.encode()).hexdigest(), 16) % 5 == 1


def _usable(d) -> bool:
    if not d.strokes:
        return False
    ink = np.concatenate(d.strokes_mm())
    return len(ink) >= MIN_INK_POINTS and float(np.ptp(ink, 0).max()) > 0


def _distorted_feats(digits, rng, reps: int):
    X, y = [], []
    for _ in range(reps):
        for d in digits:
            Y, pen, _k = distort(d, rng)
            X.append(path_features(ink_strokes(Y, pen)))
            y.append(int(d.label))
    return np.stack(X).astype(np.float32), np.array(y)


def build(data: str | Path, out: str | Path, *, mlp_reps: int = 6, mlp_epochs: int = 20,
          n_val: int = 600, n_tess: int = 200, seed: int = 0, log=print) -> Path:
    """Build and write the template file; returns its path."""
    t0 = time.time()
    digits = [d for d in load_characters(data, held_out=False) if _usable(d)]
    # enforce: no held-out writer may reach the templates
    leaked = sorted({d.writer for d in digits if is_held_out(d.writer)})
    if leaked:
        raise RuntimeError(f"build_templates: held-out writers {leaked[:5]} reached the "
                           "template set; refusing to write a contaminated file")
    fit_d = [d for d in digits if not is_validation_writer(d.writer)]
    val_d = [d for d in digits if is_validation_writer(d.writer)]
    log(f"{len(digits)} digits of {len({d.writer for d in digits})} non-held-out writers "
        f"({len(fit_d)} fit, {len(val_d)} validation)")
    rng = np.random.default_rng(seed)

    # the MLP expert: trained on distorted digits of fit writers, random orientations
    params = None
    if mlp_epochs > 0:
        X, y = _distorted_feats(fit_d, rng, mlp_reps)
        log(f"MLP training set {X.shape} ({time.time() - t0:.0f} s)")
        # scikit-learn's MLPClassifier, Adam with the cosine schedule (alpha 2.56e-3 per batch of 256: the weight
        # decay of 1e-5 per sample the shipped file's network was trained with)
        params = mlp_arrays(fit_mlp(X.reshape(len(X), -1).astype(np.float32), y, hidden=(256, 256),
                                    max_iter=mlp_epochs, batch_size=256, alpha=1e-5 * 256, random_state=seed,
                                    log=log))

    # calibration on validation writers, with templates of fit writers only
    F_fit = np.stack([path_features(d.strokes_mm()) for d in fit_d]).astype(np.float32)
    cal = TemplateRecogniser().fit(F_fit, np.array([int(d.label) for d in fit_d]),
                                   np.array([d.writer for d in fit_d]), temperature=1.0,
                                   mlp_params=params)
    val = stratified(val_d, n_val, seed)
    dists, mlp_p, y_val, models = [], [], [], []
    for d in val:
        Y, pen, _k = distort(d, rng)
        ev = cal.recognise(Y, pen)
        dists.append(ev.class_distance)
        mlp_p.append(ev.mlp_proba if ev.mlp_proba is not None else np.full(10, 0.1))
        y_val.append(int(d.label))
        models.append((Y, pen))
    dists, mlp_p, y_val = np.array(dists), np.array(mlp_p), np.array(y_val)
    best_ll, temp = -np.inf, 0.01
    for tau in np.geomspace(1e-4, 1.0, 60):
        z = -(dists - dists.min(1, keepdims=True)) / tau
        lp = z - np.log(np.exp(z).sum(1, keepdims=True))
        if params is not None:
            lp = lp + np.log(mlp_p + 1e-12)
            lp = lp - np.log(np.exp(lp).sum(1, keepdims=True))
        ll = float(lp[np.arange(len(y_val)), y_val].mean())
        if ll > best_ll:
            best_ll, temp = ll, float(tau)
    z = -(dists - dists.min(1, keepdims=True)) / temp
    p_t = np.exp(z) / np.exp(z).sum(1, keepdims=True)
    acc_dtw = float((dists.argmin(1) == y_val).mean())
    acc_mlp = float((mlp_p.argmax(1) == y_val).mean())
    if params is not None:
        p_t = p_t * mlp_p
        p_t /= p_t.sum(1, keepdims=True)
    log(f"validation: DTW {acc_dtw:.3f}, MLP {acc_mlp:.3f}, template expert "
        f"{(p_t.argmax(1) == y_val).mean():.3f}; temperature {temp:.4g} "
        f"(mean log-lik {best_ll:.3f}) ({time.time() - t0:.0f} s)")

    # Tesseract channel P(vote | true digit) on validation writers
    from isac_skill_writing.recognition._tesseract import TesseractRecogniser
    tess = TesseractRecogniser()
    counts = np.zeros((10, 11))
    n_tess = min(n_tess, len(models))
    tess_votes = []
    for s in range(0, n_tess, 25):
        for r, yy in zip(tess.recognise_many(models[s:min(s + 25, n_tess)]), y_val[s:n_tess]):
            v = 10 if r.label is None else int(r.label)
            counts[yy, v] += 1
            tess_votes.append(v)
    channel = tess_channel_from_counts(counts)
    log(f"Tesseract on {n_tess} validation digits: {np.trace(counts[:, :10]) / n_tess:.3f} "
        f"right ({time.time() - t0:.0f} s)")
    tv = np.array(tess_votes)
    p_c = p_t[:n_tess] * channel[:, tv].T
    p_c /= p_c.sum(1, keepdims=True)
    threshold = fit_threshold(p_c)
    log(f"combined on validation: {(p_c.argmax(1) == y_val[:n_tess]).mean():.3f}; "
        f"threshold {threshold:.3f} unlabels {(p_c.max(1) < threshold).mean():.3f}")

    # ship: templates of all non-held-out writers
    F = np.stack([path_features(d.strokes_mm()) for d in digits]).astype(np.float16)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    arrays = dict(
        feats=F, labels=np.array([int(d.label) for d in digits], np.uint8),
        writers=np.array([d.writer for d in digits]), ids=np.array([d.id for d in digits]),
        temperature=np.float64(temp), tess_channel=channel, threshold=np.float64(threshold),
        held_out_rule=np.array("int(sha1(writer).hexdigest(), 16) % 5 == 0 excluded"),
        meta_n_points=np.int64(N_POINTS), meta_val_acc_dtw=np.float64(acc_dtw),
        meta_val_acc_mlp=np.float64(acc_mlp), meta_tess_counts=counts,
        meta_seed=np.int64(seed), meta_source=np.array(str(Path(data).name)))
    if params is not None:
        arrays["mlp_layers"] = np.int64(len(params) // 2)
        for i, p in enumerate(params):
            arrays[f"mlp_{i}"] = p.astype(np.float16)
    np.savez_compressed(out, **arrays)
    log(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB, {len(digits)} templates) "
        f"in {time.time() - t0:.0f} s")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="UNIPEN jsonl(.gz) with writer fields")
    ap.add_argument("--out", default=str(DEFAULT_TEMPLATES))
    ap.add_argument("--mlp-epochs", type=int, default=20)
    ap.add_argument("--mlp-reps", type=int, default=6)
    ap.add_argument("--n-val", type=int, default=600)
    ap.add_argument("--n-tess", type=int, default=200)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    build(a.data, a.out, mlp_reps=a.mlp_reps, mlp_epochs=a.mlp_epochs, n_val=a.n_val,
          n_tess=a.n_tess, seed=a.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
