"""Build the digit reader and the combination it is part of, from knowledge models made THROUGH THE ARM.

Usage (the shipped file: ``--single-split``; teaching the 8,100 digits through the arm is most of the time, about
15 minutes on one core, and ``--cache`` keeps them for the next run)::

    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 python -m isac_skill_writing.recognition.build_reader \\
        --data ../shared/data/unipen-1a-dev.jsonl.gz \\
        --out skills/writing/isac_skill_writing/data/digit_reader.npz \\
        --jobs 2 --single-split --cache /tmp/arm-models.npz

What it does, on every digit of the shared file's writers that are NOT held out (the held-out ones,
``sha1(writer) % 5 == 0``, are what ``isac bench labelling --data <the shared file>`` tests on: they are
refused here, and checked absent before anything is written):

1. teaches each digit through the simulated arm, as a demonstration is taught, and learns its knowledge
   model with the arm calibration's reference (what the skill's ``learn`` does);
2. splits those writers into 4 writer-disjoint folds (by ``sha1(writer) % 5``, 1-4) and trains a
   :class:`DigitReader` on three of them (their knowledge models, ``--augment`` jittered copies and the
   writers' own pen paths) to read the fourth; the template recogniser reads it with templates of the other
   folds' writers only: every fitted choice below is made on models of writers that the parts reading them
   never saw. Cross-fitting (the default) does this for each of the 4 folds and then refits the reader on all
   of them; ``--single-split`` validates on fold 0 only and ships the reader trained on the other three, whose
   figures the file then holds exactly;
3. reads ``--n-tess`` of those models with Tesseract (the paper's recogniser) and measures its confusion
   channel P(vote | digit), in two writer-disjoint halves so that the gate is judged on votes the channel
   was not counted from;
4. fits the combination (naive Bayes in log space, see :mod:`._combined`): the template weight, the
   Tesseract weight and gate, the temperature (maximum likelihood: calibrated confidence) and the threshold
   under which a model is left unlabelled; every weight's grid holds 0 (that part left out), so the
   combination is at least as accurate as its best member on the validation models, and the build refuses to
   write a file where it is not (the file records each figure);
5. writes the reader with the combination's numbers.
"""

from __future__ import annotations

import argparse
import hashlib
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from ._reader import DEFAULT_READER, DigitReader, jitter_strokes, reader_features

__all__ = ["build", "fold_of", "main", "teach_knowledge_models"]

N_FOLDS = 4


def fold_of(writer: str) -> int:
    """The writer's validation fold, 0-3 (``sha1 % 5`` minus 1); -1 for a held-out writer."""
    return int(hashlib.sha1(writer.encode()).hexdigest(), 16) % 5 - 1


_worker: dict[str, Any] = {}


def _teach_one(d: Any) -> tuple[str, np.ndarray, np.ndarray] | None:
    from isac_sim.physics import HOME_Q, ArmPhysics

    from ..digits import teacher_path
    from ..models import KnowledgeModel
    from ..skill import _embed_full
    from ..teaching import UnreachablePathError, teach
    from ._combined import load_calibration

    if not _worker:
        _worker.update(ph=ArmPhysics(), cal=load_calibration())
    ph, cal = _worker["ph"], _worker["cal"]
    ph.reset(HOME_Q)
    try:
        ep = teach(ph, teacher_path(d))
    except UnreachablePathError:
        return None
    c = np.asarray(ep.contact, bool)
    if c.sum() < 5:
        return None
    km = KnowledgeModel.learn(ep.theta()[:, :6], pen_down=c, reference=cal["reference"], align=str(cal["align"]))
    return d.id, _embed_full(km.embedding01_, c).astype(np.float32), c


def teach_knowledge_models(digits: list[Any], *, jobs: int = 1, log=print) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Knowledge models (Y of shape (N, 2), pen-down of shape (N,)) of digits taught through the arm, by id."""
    from concurrent.futures import ProcessPoolExecutor

    out: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    t0 = time.time()
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        for i, r in enumerate(ex.map(_teach_one, digits, chunksize=32)):
            if r is not None:
                out[r[0]] = (r[1], r[2])
            if (i + 1) % 1000 == 0:
                log(f"taught {i + 1}/{len(digits)} ({time.time() - t0:.0f} s)")
    return out


def _save_cache(path: Path, models: dict[str, tuple[np.ndarray, np.ndarray]]) -> None:
    ids = sorted(models)
    lens = np.array([len(models[i][1]) for i in ids])
    np.savez_compressed(path, ids=np.array(ids), offsets=np.r_[0, np.cumsum(lens)],
                        Y=np.concatenate([models[i][0] for i in ids]), c=np.concatenate([models[i][1] for i in ids]))


def _load_cache(path: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    with np.load(path, allow_pickle=False) as z:
        o, Y, c = z["offsets"], z["Y"], z["c"]
        return {str(i): (Y[o[k]:o[k + 1]], c[o[k]:o[k + 1]]) for k, i in enumerate(z["ids"])}


_fold_state: dict[str, Any] = {}


def _fold(f: int) -> tuple[int, np.ndarray, np.ndarray]:
    # fold f read by a reader trained on the other folds and by templates of the other folds' writers only
    from ._combined import load_calibration
    from ._template import DEFAULT_TEMPLATES, TemplateRecogniser

    st = _fold_state
    X, Xa, y, fold = st["X"], st["Xa"], st["y"], st["fold"]
    tr, te = fold != f, fold == f
    rd = DigitReader(**st["params"]).fit(np.vstack([X[tr]] + [A[tr] for A in Xa]), np.tile(y[tr], 1 + len(Xa)))
    cal = load_calibration()
    full = TemplateRecogniser.load(DEFAULT_TEMPLATES)
    keep = np.array([fold_of(w) != f for w in full.writers_])
    tp = TemplateRecogniser(orientation_prior=np.asarray(cal["orientation_prior"], float),
                            temperature=float(cal["temperature"]), mlp_weight=float(cal["mlp_weight"])).fit(
        full.templates_[keep], full.labels_[keep], full.writers_[keep], mlp_params=full.mlp_params_)
    lt = np.array([np.log(tp.recognise(*st["models"][i]).proba + 1e-12)
                   for i, t in zip(st["ids"], te) if t])
    return f, rd.predict_log_proba(X[te]), lt, rd


def _softmax_log(s: np.ndarray) -> np.ndarray:
    s = s - s.max(1, keepdims=True)
    return s - np.log(np.exp(s).sum(1, keepdims=True))


def _combine(lr: np.ndarray, lt: np.ndarray, w_t: float, T: float) -> np.ndarray:
    return _softmax_log((lr + w_t * lt) / T)


def _fit_temperature(s: np.ndarray, y: np.ndarray) -> float:
    taus = np.geomspace(0.2, 5.0, 60)
    ll = [_softmax_log(s / t)[np.arange(len(y)), y].mean() for t in taus]
    return float(taus[int(np.argmax(ll))])


def build(data: str | Path, out: str | Path = DEFAULT_READER, *, augment: int = 0, pen_paths: bool = True,
          cross_fit: bool = True,
          n_tess: int = 1500,
          jobs: int = 1, cache: str | Path | None = None, max_unlabelled: float = 0.01, seed: int = 0,
          reader_params: dict[str, Any] | None = None, log=print) -> Path:
    """Teach, fit and write the reader file; returns its path."""
    from ..digits import is_held_out, load_digits
    from ._combined import fit_threshold, reliability, tess_channel_from_counts
    from ._ink import MIN_INK_POINTS, ink_strokes
    from ._tesseract import TesseractRecogniser

    t0 = time.time()
    digits = [d for d in load_digits(data) if not is_held_out(d.writer)
              and sum(len(s) for s in d.strokes) >= MIN_INK_POINTS]
    if any(fold_of(d.writer) < 0 for d in digits):
        raise RuntimeError("build_reader: a held-out writer reached the training set")
    cache = Path(cache) if cache else None
    models = _load_cache(cache) if cache and cache.exists() else {}
    todo = [d for d in digits if d.id not in models]
    if todo:
        log(f"teaching {len(todo)} digits through the arm ({jobs} processes)")
        models.update(teach_knowledge_models(todo, jobs=jobs, log=log))
        if cache:
            _save_cache(cache, models)
    digits = [d for d in digits if d.id in models]
    y = np.array([int(d.label) for d in digits])
    writers = np.array([d.writer for d in digits])
    fold = np.array([fold_of(w) for w in writers])
    strokes = [ink_strokes(*models[d.id]) for d in digits]
    log(f"{len(digits)} knowledge models of {len(set(writers))} writers ({time.time() - t0:.0f} s)")

    rng = np.random.default_rng(seed)
    X = np.array([reader_features(s) for s in strokes])
    Xa = [np.array([reader_features(jitter_strokes(s, rng)) for s in strokes]) for _ in range(augment)]
    if pen_paths:  # the writers' own pen paths, upright: the same digits as the arm did not draw them
        Xa.append(np.array([reader_features(d.strokes_mm()) for d in digits]))
    log(f"features {X.shape} x {1 + len(Xa)} ({time.time() - t0:.0f} s)")
    params = {"random_state": seed, **(reader_params or {})}

    # 2. out-of-fold reader and template evidence (folds in parallel: forked workers share the features)
    n_val = N_FOLDS if cross_fit else 1
    _fold_state.update(X=X, Xa=Xa, y=y, fold=fold, params=params, models=models, ids=[d.id for d in digits])
    lr = np.zeros((len(y), 10))
    lt = np.zeros((len(y), 10))
    fold_readers = {}
    import multiprocessing as mp

    with mp.get_context("fork").Pool(max(1, min(jobs, n_val))) as pool:
        for f, lr_f, lt_f, rd_f in pool.imap_unordered(_fold, range(n_val)):
            te = fold == f
            lr[te], lt[te], fold_readers[f] = lr_f, lt_f, rd_f
            log(f"fold {f}: reader {(lr_f.argmax(1) == y[te]).mean():.4f}, templates "
                f"{(lt_f.argmax(1) == y[te]).mean():.4f} on {te.sum()} models of {len(set(writers[te]))} writers "
                f"({time.time() - t0:.0f} s)")
    _fold_state.clear()
    # from here on, only models read out of fold count (all of them when cross-fitting, else fold 0's)
    val = fold < n_val
    lr, lt, y_all, y = lr[val], lt[val], y, y[val]
    acc_reader, acc_template = float((lr.argmax(1) == y).mean()), float((lt.argmax(1) == y).mean())

    # 4a. reader x templates: weight by accuracy (ties: likelihood), temperature by likelihood
    best = None
    for w_t in (0.0, 0.1, 0.2, 0.35, 0.5, 0.75, 1.0):
        T = _fit_temperature(lr + w_t * lt, y)
        lp = _combine(lr, lt, w_t, T)
        key = ((lp.argmax(1) == y).mean(), lp[np.arange(len(y)), y].mean())
        if best is None or key > best[0]:
            best = (key, w_t, T)
    (acc_rt, _), w_t, T = best
    s0 = lr + w_t * lt
    log(f"reader {acc_reader:.4f}, templates {acc_template:.4f}, reader x templates^{w_t} {acc_rt:.4f} "
        f"(temperature {T:.3f})")

    # 3. Tesseract's votes on a stratified, writer-spread subset
    vid = [d.id for d, v in zip(digits, val) if v]
    order = rng.permutation(len(y))
    sub = np.sort(np.concatenate([order[y[order] == c][: n_tess // 10] for c in range(10)]))
    tess = TesseractRecogniser()
    votes = []
    for s in range(0, len(sub), 25):
        votes += [10 if r.label is None else int(r.label)
                  for r in tess.recognise_many([models[vid[i]] for i in sub[s:s + 25]])]
    votes = np.array(votes)
    ys = y[sub]
    acc_tess = float((votes == ys).mean())
    log(f"Tesseract alone {acc_tess:.4f} on {len(sub)} models ({time.time() - t0:.0f} s)")
    half = np.array([int(hashlib.sha1(w.encode()).hexdigest(), 16) // 5 % 2 for w in writers[val][sub]])
    counts = np.zeros((10, 11))
    np.add.at(counts, (ys, votes), 1)
    log_ch_cross = np.zeros((len(sub), 10))
    for h in (0, 1):  # the channel each vote is weighed with was counted on the other half's writers
        c_h = np.zeros((10, 11))
        np.add.at(c_h, (ys[half != h], votes[half != h]), 1)
        log_ch_cross[half == h] = np.log(tess_channel_from_counts(c_h)[:, votes[half == h]].T)
    channel = tess_channel_from_counts(counts)

    # 4b. gate and Tesseract weight, judged on the subset with the cross-counted channel
    conf0 = np.exp(_softmax_log(s0[sub] / T)).max(1)
    rows = []
    for w_s in (0.0, 0.25, 0.5, 1.0):
        for gate in np.unique(np.r_[np.quantile(conf0, np.linspace(0.0, 0.3, 16)), 0.0]):
            s = s0[sub] + np.where((conf0 < gate)[:, None], w_s * log_ch_cross, 0.0)
            rows.append(((s.argmax(1) == ys).mean(), -(conf0 < gate).mean(), -w_s, float(gate)))
    acc_g, neg_share, neg_w, gate = max(rows)  # most accurate; ties: the least Tesseract
    w_s = -neg_w
    if w_s == 0.0:
        gate = 0.0
    log(f"Tesseract gate {gate:.4f} (consulted on {-neg_share:.3f}), weight {w_s}: {acc_g:.4f} on the subset "
        f"against {(s0[sub].argmax(1) == ys).mean():.4f} without it")

    # 4c. threshold, calibration figures and the never-worse rule (on the folds; Tesseract where measured)
    lp = _combine(lr, lt, w_t, T)
    acc_comb = float((lp.argmax(1) == y).mean())
    members = {"reader": acc_reader, "templates": acc_template}
    if acc_comb < max(members.values()):  # by the grid above this cannot happen; kept as the rule itself
        raise RuntimeError(f"build_reader: the combination ({acc_comb:.4f}) loses to a member {members}")
    threshold = fit_threshold(np.exp(lp), max_unlabelled)
    conf = np.exp(lp).max(1)
    rel = reliability(conf, lp.argmax(1) == y)
    labelled = conf >= threshold
    per_class = [float((lp.argmax(1)[y == c] == c).mean()) for c in range(10)]
    log(f"combined {acc_comb:.4f} (per class {min(per_class):.3f}-{max(per_class):.3f}); threshold "
        f"{threshold:.4f}: unlabelled {1 - labelled.mean():.4f}, right among labelled "
        f"{(lp.argmax(1) == y)[labelled].mean():.4f}; ECE {rel['ece']:.4f}")

    # 5. the shipped reader: every non-held-out writer when cross-fitting, else the one the figures are of
    if cross_fit:
        reader = DigitReader(**params).fit(np.vstack([X] + Xa), np.tile(y_all, 1 + len(Xa)))
        trained_on = sorted(set(writers))
    else:
        reader = fold_readers[0]
        trained_on = sorted(set(writers[fold != 0]))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    reader.save(out, writers=np.array(trained_on), cross_fit=np.bool_(cross_fit), template_weight=np.float64(w_t),
                temperature=np.float64(T), tess_weight=np.float64(w_s), tess_gate=np.float64(gate),
                tess_channel=channel, tess_counts=counts, threshold=np.float64(threshold),
                val_accuracy_reader=np.float64(acc_reader), val_accuracy_template=np.float64(acc_template),
                val_accuracy_reader_template=np.float64(acc_rt), val_accuracy_combined=np.float64(acc_comb),
                val_accuracy_tesseract=np.float64(acc_tess), val_per_class=np.array(per_class),
                val_reliability_accuracy=np.array(rel["accuracy"]), val_reliability_count=np.array(rel["count"]),
                val_ece=np.float64(rel["ece"]), n_models=np.int64(len(y_all)), n_validation=np.int64(len(y)),
                augment=np.int64(augment),
                pen_paths=np.bool_(pen_paths),
                seed=np.int64(seed), source=np.array(Path(data).name),
                rule=np.array("non-held-out writers only (held out: int(sha1(writer).hexdigest(), 16) % 5 == 0); "
                              "folds: sha1 % 5 = 1..4"))
    log(f"wrote {out} ({out.stat().st_size / 1e6:.2f} MB) in {time.time() - t0:.0f} s")
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="UNIPEN jsonl(.gz) with writer fields (the shared 1a file)")
    ap.add_argument("--out", default=str(DEFAULT_READER))
    ap.add_argument("--augment", type=int, default=0, help="jittered copies of each training model")
    ap.add_argument("--single-split", action="store_true",
                    help="validate on fold 0 only and ship the reader trained on the other three folds (a quarter "
                         "of the work of cross-fitting the four folds and refitting on all)")
    ap.add_argument("--no-pen-paths", action="store_true", help="train on the knowledge models only, not also on "
                    "the writers' own pen paths")
    ap.add_argument("--n-tess", type=int, default=1500, help="models read by Tesseract for its channel and gate")
    ap.add_argument("--jobs", type=int, default=1, help="processes teaching through the arm and fitting the folds")
    ap.add_argument("--cache", default=None, help="npz of taught knowledge models, read if there, else written")
    ap.add_argument("--max-unlabelled", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    build(a.data, a.out, augment=a.augment, pen_paths=not a.no_pen_paths, cross_fit=not a.single_split,
          n_tess=a.n_tess, jobs=a.jobs, cache=a.cache, max_unlabelled=a.max_unlabelled, seed=a.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
