"""Calibrate the recogniser on knowledge models made THROUGH THE SIMULATED ARM (validation writers).

Usage::

    OPENBLAS_NUM_THREADS=1 python -m isac_skill_writing.build.calibrate_arm \\
        --data ../shared/data/unipen-1a-dev.jsonl.gz \\
        --out skills/writing/isac_skill_writing/data/arm_calibration.npz

Why: the synthetic stand-ins of ``distort`` draw the knowledge model's orientation uniformly from
the 8 of the dihedral group, but through the arm it is not arbitrary. The complete-graph spatial
ISOMAP is classical MDS (PCA) of the joint samples, and the skill aligns it with the body's joint-space
directions of the surface's axes, computed from its kinematics
(:func:`~isac_handwriting.models.body_reference`; the first version of this script fitted that reference
here, and found the same directions). What is left to measure is how the aligned models look to the
recognisers. This script teaches ``--n`` digits of VALIDATION writers (non-held-out, sha1 % 5 == 1,
whose digits are not used as templates here: templates of the other non-held-out writers only)
through the body (``--body``, default: the default body), exactly as a demonstration is taught, learns
each knowledge model as the skill does, and fits:

1. ``orientation_prior`` (8,): how often each D4 orientation is the best for the true digit after
   that alignment (Laplace counts: no orientation is ever given zero weight).
2. ``temperature`` (softmax of the template distances, maximum likelihood), ``mlp_weight`` (0 or 1,
   by validation accuracy: the MLP was trained on uniformly oriented digits).
3. ``tess_channel`` (10, 11): Tesseract's confusions on these models; ``tess_gate``: template
   confidence at or above which Tesseract is not consulted (it is slow and weak); ``threshold``:
   combined confidence below which a model is left unlabelled (about ``--max-unlabelled``).

No joint-space array is written: the file holds nothing of the body's geometry (``meta_body`` names the
body it was measured through).

Held-out writers are refused; every fitted number is written with the counts it came from.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from isac_handwriting.reading import orient_features
from isac_skill_writing.recognition._mlp import mlp_from_arrays
from isac_skill_writing.recognition._template import DEFAULT_TEMPLATES, TemplateRecogniser
from isac_skill_writing.build.templates import is_validation_writer

__all__ = ["DEFAULT_CALIBRATION", "calibrate", "main"]

from isac_handwriting.reading import DEFAULT_CALIBRATION


def _logsumexp(a: np.ndarray, axis: int) -> np.ndarray:
    m = a.max(axis=axis, keepdims=True)
    return np.squeeze(m, axis) + np.log(np.exp(a - m).sum(axis=axis))


def _teach_all(data, n: int, seed: int, log, taught=None, body=None):
    from isac_handwriting.strokes import load_characters as sim_load, teacher_path
    from isac_handwriting.teaching import UnreachablePathError, reach_centre_mm, teach
    from isac_arch.body.physics import BodyPhysics

    from isac_handwriting.strokes import stratified
    from isac_handwriting.strokes import is_held_out

    digits = [d for d in sim_load(data) if is_validation_writer(d.writer)]
    if any(is_held_out(d.writer) for d in digits):
        raise RuntimeError("calibrate_arm: a held-out writer reached the calibration set")
    ph = BodyPhysics.of(body)  # None: the default body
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
    mlp = mlp_from_arrays(rec.mlp_params_)  # the templates' MLP expert, per orientation
    for Y, c, _ in models:
        f = rec.features(Y, c)
        D.append(rec.orientation_class_distances(f)[0])
        P.append(mlp.predict_proba(orient_features(f).reshape(8, -1)))
    return np.array(D), np.array(P)


def calibrate(data: str | Path, out: str | Path = DEFAULT_CALIBRATION, *, n: int = 1000, seed: int = 123,
              n_tess: int = 1000, max_unlabelled: float = 0.015, taught: str | Path | None = None,
              body: Any = None, log=print) -> Path:
    """Teach, fit and write the arm calibration file; returns its path.

    ``body``: a BodySpec or an installed body's name (None: the default body); ``taught`` demonstrations must
    have been taught through it.
    """
    from isac_arch.body import load_body

    from isac_handwriting.models import body_reference
    from isac_handwriting.reading import fit_threshold
    from isac_skill_writing.recognition import tess_channel_from_counts
    from isac_skill_writing.recognition._tesseract import TesseractRecogniser

    body = body if body is not None and not isinstance(body, str) else load_body(body)

    t0 = time.time()
    full = TemplateRecogniser.load(DEFAULT_TEMPLATES)
    keep = np.array([not is_validation_writer(w) for w in full.writers_])
    rec = TemplateRecogniser().fit(full.templates_[keep], full.labels_[keep], full.writers_[keep],
                                   temperature=full.temperature_, mlp_params=full.mlp_params_)
    from isac_handwriting.build.taught import load_taught

    demos = _teach_all(data, n, seed, log, load_taught(taught) if taught else None, body)
    y = np.array([int(d.label) for d, _, _ in demos])
    log(f"({time.time() - t0:.0f} s)")

    # 1. the knowledge models, aligned as the skill aligns them: the body's reference
    reference = body_reference(body)
    # orientation prior after alignment
    lin = _models(demos, reference, "linear")
    D, P = _evidence(rec, lin)
    k_lin = D[np.arange(len(y)), :, y].argmin(1)
    counts_o = np.bincount(k_lin, minlength=8)
    prior = (counts_o + 1.0) / (counts_o.sum() + 8.0)
    log(f"aligned best-orientation counts {counts_o.tolist()}; prior {prior.round(4).tolist()} "
        f"({time.time() - t0:.0f} s)")

    # 2. temperature and MLP weight, maximum likelihood / accuracy on these models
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

    # 3. Tesseract channel, gate and threshold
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
        out, orientation_prior=prior, orientation_counts=counts_o, temperature=np.float64(temperature),
        mlp_weight=np.float64(mlp_weight), tess_channel=channel, tess_counts=counts,
        tess_gate=np.float64(gate), threshold=np.float64(threshold),
        meta_body=np.array(body.name), meta_n_joints=np.int64(body.n_joints),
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
    ap.add_argument("--body", default=None, help="the body to teach through (an installed body's name; default: "
                    "the default body)")
    ap.add_argument("--taught", default=None, help="npz of demonstrations taught through the arm (build_reader's "
                    "--taught cache): digits found there are not taught again")
    a = ap.parse_args(argv)
    calibrate(a.data, a.out, n=a.n, seed=a.seed, n_tess=a.n_tess, max_unlabelled=a.max_unlabelled,
              taught=a.taught, body=a.body)
    return 0


if __name__ == "__main__":
    sys.exit(main())
