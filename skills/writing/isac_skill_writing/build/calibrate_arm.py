"""Calibrate the recogniser on knowledge models made THROUGH THE SIMULATED ARM (validation writers).

Usage::

    OPENBLAS_NUM_THREADS=1 python -m isac_skill_writing.build.calibrate_arm \\
        --data ../shared/data/unipen-1a-dev.jsonl.gz \\
        --out skills/writing/isac_skill_writing/data/arm_calibration.npz

Why: the synthetic stand-ins of ``distort`` draw the knowledge model's orientation uniformly from
the 8 of the dihedral group, but through the arm it is not arbitrary. The complete-graph spatial
ISOMAP is classical MDS (PCA) of the joint samples; the page is always the same plane of joint
space, so the joint-space directions of "right" and "up the page" are properties of the arm, not of
the digit. This script teaches ``--n`` digits of VALIDATION writers (non-held-out, sha1 % 5 == 1,
whose digits are not used as templates here: templates of the other non-held-out writers only)
through the arm, exactly as a demonstration is taught, and learns from them:

1. ``reference`` (6, 2): the joint-space directions of the upright axes. Each raw embedding's
   best orientation (for its true digit, D4 only) tells how its MDS axes map onto upright ones;
   the mean of the mapped axis loadings, followed by the least-squares 2 x 2 map from the
   rotation-aligned embeddings to the writers' own pen paths (the joint space's anisotropy), is the
   reference that :class:`~isac_handwriting.models.SpatialIsomap` (``align="linear"``) maps
   every knowledge model with, from the joint samples alone.
2. ``orientation_prior`` (8,): how often each D4 orientation is the best for the true digit after
   that alignment (Laplace counts: no orientation is ever given zero weight).
3. ``temperature`` (softmax of the template distances, maximum likelihood), ``mlp_weight`` (0 or 1,
   by validation accuracy: the MLP was trained on uniformly oriented digits).
4. ``tess_channel`` (10, 11): Tesseract's confusions on these models; ``tess_gate``: template
   confidence at or above which Tesseract is not consulted (it is slow and weak); ``threshold``:
   combined confidence below which a model is left unlabelled (about ``--max-unlabelled``).

Held-out writers are refused; every fitted number is written with the counts it came from.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

from isac_handwriting.reading import D4
from isac_handwriting.reading import orient_features, path_features
from isac_handwriting.reading import ink_strokes
from isac_skill_writing.recognition._mlp import mlp_forward
from isac_skill_writing.recognition._template import DEFAULT_TEMPLATES, TemplateRecogniser
from isac_skill_writing.build.templates import is_validation_writer

__all__ = ["DEFAULT_CALIBRATION", "calibrate", "main"]

from isac_handwriting.reading import DEFAULT_CALIBRATION


def _logsumexp(a: np.ndarray, axis: int) -> np.ndarray:
    m = a.max(axis=axis, keepdims=True)
    return np.squeeze(m, axis) + np.log(np.exp(a - m).sum(axis=axis))


def _teach_all(data, n: int, seed: int, log, taught=None):
    from isac_handwriting.strokes import load_characters as sim_load, teacher_path
    from isac_handwriting.teaching import UnreachablePathError, reach_centre_mm, teach
    from isac_arch.body.physics import BodyPhysics

    from isac_handwriting.strokes import stratified
    from isac_handwriting.strokes import is_held_out

    digits = [d for d in sim_load(data) if is_validation_writer(d.writer)]
    if any(is_held_out(d.writer) for d in digits):
        raise RuntimeError("calibrate_arm: a held-out writer reached the calibration set")
    ph = BodyPhysics.of()  # the default body: the arm the shipped calibration is made for
    at = reach_centre_mm(ph.spec)
    out = []
    for d in stratified(digits, n, seed):
        if taught is not None and d.id in taught:  # taught before, on this arm (build_reader --taught)
            q, c = taught[d.id]
            if int(c.sum()) >= 5:
                out.append((d, q[:, :-1], np.asarray(c, bool)))
            continue
        ph.reset()
        try:
            ep = teach(ph, teacher_path(d, at=at))
        except UnreachablePathError:
            continue
        if int(ep.contact.sum()) >= 5:
            out.append((d, ep.theta()[:, :-1], np.asarray(ep.contact, bool)))
    log(f"taught {len(out)} validation-writer digits of {len({d.writer for d, _, _ in out})} writers")
    return out


def _models(demos, reference, align):
    from isac_handwriting.models import KnowledgeModel
    from isac_handwriting.skill import embed_full

    res = []
    for d, q, c in demos:
        km = KnowledgeModel.learn(q, pen_down=c, reference=reference, align=align)
        res.append((embed_full(km.embedding01_, c), c, km))
    return res


def _evidence(rec: TemplateRecogniser, models):
    D, P = [], []
    for Y, c, _ in models:
        f = rec.features(Y, c)
        D.append(rec.orientation_class_distances(f)[0])
        P.append(np.exp(mlp_forward(rec.mlp_params_, orient_features(f).reshape(8, -1))))
    return np.array(D), np.array(P)


def calibrate(data: str | Path, out: str | Path = DEFAULT_CALIBRATION, *, n: int = 1000, seed: int = 123,
              n_tess: int = 1000, max_unlabelled: float = 0.015, taught: str | Path | None = None,
              log=print) -> Path:
    """Teach, fit and write the arm calibration file; returns its path."""
    from isac_handwriting.reading import fit_threshold
    from isac_skill_writing.recognition import tess_channel_from_counts
    from isac_skill_writing.recognition._tesseract import TesseractRecogniser

    t0 = time.time()
    full = TemplateRecogniser.load(DEFAULT_TEMPLATES)
    keep = np.array([not is_validation_writer(w) for w in full.writers_])
    rec = TemplateRecogniser().fit(full.templates_[keep], full.labels_[keep], full.writers_[keep],
                                   temperature=full.temperature_, mlp_params=full.mlp_params_)
    from isac_handwriting.build.taught import load_taught

    demos = _teach_all(data, n, seed, log, load_taught(taught) if taught else None)
    y = np.array([int(d.label) for d, _, _ in demos])
    log(f"({time.time() - t0:.0f} s)")

    # 1a. raw MDS axes -> upright axes: mean loading of each upright axis (unit rows)
    raw = _models(demos, None, "axes")
    D_raw, _ = _evidence(rec, raw)
    k_best = D_raw[np.arange(len(y)), :, y].argmin(1)
    dsort = np.sort(D_raw[np.arange(len(y)), :, y], axis=1)
    sure = (dsort[:, 1] - dsort[:, 0]) > np.quantile(dsort[:, 1] - dsort[:, 0], 0.25)
    Bu = []
    for (d, q, c), (_, _, km), k in zip(demos, raw, k_best):
        X = q[c]
        B = np.linalg.lstsq(km.isomap.embedding_, X - X.mean(0), rcond=None)[0]
        b = D4[k] @ B
        Bu.append(b / np.linalg.norm(b, axis=1, keepdims=True))
    R = np.array(Bu)[sure].mean(0).T  # (6, 2)
    consistency = np.linalg.norm(R, axis=0)
    R = R / consistency
    log(f"raw best-orientation counts {np.bincount(k_best, minlength=8).tolist()}; reference "
        f"consistency (mean of unit loadings) {consistency.round(3).tolist()}")
    # 1b. the joint space's anisotropy: rotation-aligned ink -> the writer's own pen path
    rot = _models(demos, R, "rotation")
    A, T = [], []
    for (d, _, _), (Y, c, _) in zip(demos, rot):
        fe = path_features(ink_strokes(Y, c))[:, :2]
        ft = path_features(d.strokes_mm())[:, :2]
        A.append(fe - fe.mean(0))
        T.append(ft - ft.mean(0))
    G = np.linalg.lstsq(np.concatenate(A), np.concatenate(T), rcond=None)[0]
    reference = R @ G
    log(f"anisotropy map G = {G.round(3).tolist()} (singular values "
        f"{np.linalg.svd(G)[1].round(3).tolist()})")

    # 2. orientation prior after alignment
    lin = _models(demos, reference, "linear")
    D, P = _evidence(rec, lin)
    k_lin = D[np.arange(len(y)), :, y].argmin(1)
    counts_o = np.bincount(k_lin, minlength=8)
    prior = (counts_o + 1.0) / (counts_o.sum() + 8.0)
    log(f"aligned best-orientation counts {counts_o.tolist()}; prior {prior.round(4).tolist()} "
        f"({time.time() - t0:.0f} s)")

    # 3. temperature and MLP weight, maximum likelihood / accuracy on these models
    def template_logp(tau, w):
        lp = _logsumexp(np.log(prior)[None, :, None] - D / tau, axis=1)
        if w > 0:
            lp = lp + w * np.log(np.einsum("k,nkc->nc", prior, P) + 1e-12)
        return lp - _logsumexp(lp, axis=1)[:, None]

    best = None
    for w in (0.0, 1.0):
        for tau in np.geomspace(1e-3, 0.2, 40):
            lp = template_logp(tau, w)
            key = ((lp.argmax(1) == y).mean(), lp[np.arange(len(y)), y].mean())
            if best is None or key > best[0]:
                best = (key, float(tau), w)
    (acc_t, ll), temperature, mlp_weight = best
    # ML temperature at that MLP weight (accuracy is flat in tau; likelihood decides)
    taus = np.geomspace(1e-3, 0.2, 40)
    lls = [template_logp(t, mlp_weight)[np.arange(len(y)), y].mean() for t in taus]
    temperature = float(taus[int(np.argmax(lls))])
    lp_t = template_logp(temperature, mlp_weight)
    p_t = np.exp(lp_t)
    acc_t = float((lp_t.argmax(1) == y).mean())
    log(f"template expert on validation: {acc_t:.3f} (temperature {temperature:.4g}, mlp_weight "
        f"{mlp_weight})")

    # 4. Tesseract channel, gate and threshold
    tess = TesseractRecogniser()
    n_tess = min(n_tess, len(lin))
    votes = []
    for s in range(0, n_tess, 25):
        votes += [10 if r.label is None else int(r.label)
                  for r in tess.recognise_many([(Y, c) for Y, c, _ in lin[s:min(s + 25, n_tess)]])]
    votes = np.array(votes)
    yt, pt = y[:n_tess], p_t[:n_tess]
    counts = np.zeros((10, 11))
    np.add.at(counts, (yt, votes), 1)
    channel = tess_channel_from_counts(counts)
    pc = pt * channel[:, votes].T
    pc /= pc.sum(1, keepdims=True)
    log(f"Tesseract alone {float((votes == yt).mean()):.3f}; templates x Tesseract "
        f"{float((pc.argmax(1) == yt).mean()):.3f} ({time.time() - t0:.0f} s)")
    conf_t = pt.max(1)
    gates = np.unique(np.r_[np.quantile(conf_t, np.linspace(0, 0.5, 26)), 1.01])
    rows = []
    for g in gates:
        p = np.where((conf_t < g)[:, None], pc, pt)
        rows.append(((p.argmax(1) == yt).mean(), -(conf_t < g).mean(), g))
    acc_g, neg_share, gate = max(rows)  # most accurate; ties: the least Tesseract
    # the gate must leave the median model without Tesseract (the labelling time goal)
    if -neg_share > 0.5:
        gate = float(np.quantile(conf_t, 0.5))
    p_final = np.where((conf_t < gate)[:, None], pc, pt)
    threshold = fit_threshold(p_final, max_unlabelled)
    lab = p_final.max(1) >= threshold
    log(f"tess_gate {gate:.4f}: consulted on {(conf_t < gate).mean():.3f}, combined "
        f"{(p_final.argmax(1) == yt).mean():.3f}; threshold {threshold:.4f}: right and labelled "
        f"{((p_final.argmax(1) == yt) & lab).mean():.3f}, unlabelled {1 - lab.mean():.3f}")

    out = Path(out)
    np.savez_compressed(
        out, reference=reference, align=np.array("linear"), reference_rotation=R, anisotropy=G,
        orientation_prior=prior, orientation_counts=counts_o, temperature=np.float64(temperature),
        mlp_weight=np.float64(mlp_weight), tess_channel=channel, tess_counts=counts,
        tess_gate=np.float64(gate), threshold=np.float64(threshold),
        meta_n=np.int64(len(y)), meta_writers=np.int64(len({d.writer for d, _, _ in demos})),
        meta_val_acc_template=np.float64(acc_t), meta_seed=np.int64(seed),
        meta_source=np.array(Path(data).name),
        meta_rule=np.array("validation writers only: int(sha1(writer).hexdigest(), 16) % 5 == 1"))
    log(f"wrote {out} in {time.time() - t0:.0f} s")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="UNIPEN jsonl(.gz) with writer fields")
    ap.add_argument("--out", default=str(DEFAULT_CALIBRATION))
    ap.add_argument("--n", type=int, default=1000, help="validation-writer digits to teach")
    ap.add_argument("--n-tess", type=int, default=1000)
    ap.add_argument("--max-unlabelled", type=float, default=0.015)
    ap.add_argument("--seed", type=int, default=123)
    ap.add_argument("--taught", default=None, help="npz of demonstrations taught through the arm (build_reader's "
                    "--taught cache): digits found there are not taught again")
    a = ap.parse_args(argv)
    calibrate(a.data, a.out, n=a.n, seed=a.seed, n_tess=a.n_tess, max_unlabelled=a.max_unlabelled,
              taught=a.taught)
    return 0


if __name__ == "__main__":
    sys.exit(main())
