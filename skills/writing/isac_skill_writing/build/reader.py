"""Build the digit reader and the combination it is part of, from knowledge models made THROUGH THE ARM.

Usage (the shipped file: cross-fitted; teaching the 8,138 digits through the arm is about 50 minutes on two busy
cores, and ``--taught`` keeps the demonstrations for the next run; the five readers about 25 minutes)::

    OPENBLAS_NUM_THREADS=1 OMP_NUM_THREADS=1 nice -n 10 python -m isac_skill_writing.build.reader \\
        --data ../shared/data/unipen-1a-dev.jsonl.gz \\
        --out skills/writing/isac_skill_writing/data/digit_reader.npz \\
        --jobs 2 --taught /tmp/taught.npz --n-tess 1000

What it does, on every digit of the shared file's writers that are NOT held out (the held-out ones,
``sha1(writer) % 5 == 0``, are what ``isac bench labelling --data <the shared file>`` tests on: they are
refused here, and checked absent before anything is written):

1. teaches each digit through the simulated arm, as a demonstration is taught, and learns its knowledge
   model with the body's reference (:func:`~isac_handwriting.models.body_reference`, what the skill's
   ``learn`` does);
2. splits those writers into 4 writer-disjoint folds (by ``sha1(writer) % 5``, 1-4) and trains a
   :class:`DigitReader` on three of them (their knowledge models, ``--augment`` jittered copies and the
   writers' own pen paths, each digit weighed by ``--writer-balance``) to read the fourth; the template
   recogniser reads it with templates of the other folds' writers only, and a :class:`._cnn.PictureNet` trained on
   the other folds' pictures reads it too (``--no-cnn``: none): every fitted choice below is made on
   models of writers that the parts reading them never saw. Cross-fitting (the default) does this for each of
   the 4 folds and then refits the reader on all of them; ``--single-split`` validates on fold 0 only and
   ships the reader trained on the other three, whose figures the file then holds exactly;
3. reads ``--n-tess`` of those models with Tesseract (the paper's recogniser) and measures its confusion
   channel P(vote | digit), in two writer-disjoint halves so that the gate is judged on votes the channel
   was not counted from;
4. fits the combination (naive Bayes in log space, see :mod:`._combined`): the reader's, the templates' and the
   picture network's weights (:func:`fit_combination`: each member alone is in the grid), the Tesseract weight and gate (kept
   only if its gain is beyond chance, McNemar p < 0.05), the temperature (maximum likelihood: calibrated
   confidence) and the threshold under which a model is left unlabelled; so the combination is at least as
   accurate as its best member on the validation models, and the build refuses to write a file where it is
   not (the file records each figure);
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

from isac_skill_writing.recognition import DEFAULT_READER, DigitReader
from isac_handwriting.build.taught import fold_of, knowledge_models, load_taught, save_taught, teach_demonstrations
from isac_handwriting.reading import jitter_strokes, reader_features, warp_strokes

__all__ = ["build", "main"]

N_FOLDS = 4
#: jittered copies of each training model, and the jitter's strength (the strength chosen on validation folds
#: 0 and 1; four copies against two on all four folds, with writer weights: combined 98.22 -> 98.28 %, mean
#: over writers 97.47 -> 97.73 %: see data/README.md)
AUGMENT, JITTER = 4, 1.5
#: each training digit weighs n_w ** -WRITER_BALANCE, n_w its writer's digits (0: every digit alike; 1: every
#: writer alike): seven of the 106 training writers give 45 % of the digits. 0.5 read the validation folds as
#: well pooled and better writer by writer (mean over writers 97.31 -> 97.44 %: data/README.md)
WRITER_BALANCE = 0.5
#: each jittered copy is first elastically distorted (:func:`warp_strokes`, 1 sd of the displacements this share of
#: the ink's size): the reader alone, on the four folds out of fold, 98.10 -> 98.23 %, mean over writers
#: 97.47 -> 97.62 % (data/README.md)
WARP = 0.05
#: the picture network (the combination's third member, :class:`._cnn.PictureNet`) trains on the knowledge models'
#: pictures, this many of the jittered copies' and the pen paths', for CNN_EPOCHS epochs
CNN_COPIES, CNN_EPOCHS = 2, 8


_fold_state: dict[str, Any] = {}


def _fold(f: int) -> tuple[int, np.ndarray, np.ndarray]:
    # fold f read by a reader trained on the other folds and by templates of the other folds' writers only
    from isac_handwriting.reading import load_calibration
    from isac_skill_writing.recognition._template import DEFAULT_TEMPLATES, TemplateRecogniser

    from isac_handwriting.reading import PictureNet

    st = _fold_state
    X, Xa, y, fold, sw, pics = st["X"], st["Xa"], st["y"], st["fold"], st["weight"], st["pics"]

    def net(rows):  # the picture network on these models' pictures (None: no picture network)
        if pics is None:
            return None
        k = len(pics)
        return PictureNet(max_iter=st["cnn_epochs"], random_state=st["params"]["random_state"]).fit(
            pics[:, rows].reshape(-1, *pics.shape[2:]), np.tile(y[rows], k), sample_weight=np.tile(sw[rows], k))

    if f is None:  # the shipped reader of a cross-fit: every fold
        every = np.ones(len(y), bool)
        return None, None, None, None, DigitReader(**st["params"]).fit(
            np.vstack([X] + Xa), np.tile(y, 1 + len(Xa)), sample_weight=np.tile(sw, 1 + len(Xa))), net(every)
    tr, te = fold != f, fold == f
    rd = DigitReader(**st["params"]).fit(np.vstack([X[tr]] + [A[tr] for A in Xa]), np.tile(y[tr], 1 + len(Xa)),
                                         sample_weight=np.tile(sw[tr], 1 + len(Xa)))
    nt = net(tr)
    lc = None if nt is None else nt.predict_log_proba(pics[0, te])
    cal = load_calibration()
    full = TemplateRecogniser.load(DEFAULT_TEMPLATES)
    keep = np.array([fold_of(w) != f for w in full.writers_])
    tp = TemplateRecogniser(orientation_prior=np.asarray(cal["orientation_prior"], float),
                            temperature=float(cal["temperature"]), mlp_weight=float(cal["mlp_weight"])).fit(
        full.templates_[keep], full.labels_[keep], full.writers_[keep], mlp_params=full.mlp_params_)
    lt = np.array([np.log(tp.recognise(*st["models"][i]).proba + 1e-12)
                   for i, t in zip(st["ids"], te) if t])
    return f, rd.predict_log_proba(X[te]), lt, lc, rd, nt


def _writer_mean(right: np.ndarray, writers: np.ndarray) -> float:
    # each writer's own accuracy, averaged: a writer of 750 digits counts as much as one of 20
    return float(np.mean([right[writers == w].mean() for w in np.unique(writers)]))


def _softmax_log(s: np.ndarray) -> np.ndarray:
    s = s - s.max(1, keepdims=True)
    return s - np.log(np.exp(s).sum(1, keepdims=True))


def build(data: str | Path, out: str | Path = DEFAULT_READER, *, augment: int = AUGMENT, jitter: float = JITTER,
          pen_paths: bool = True, writer_balance: float = WRITER_BALANCE, warp: float = WARP,
          cnn: bool = True, cnn_copies: int = CNN_COPIES, cnn_epochs: int = CNN_EPOCHS,
          cross_fit: bool = True,
          n_tess: int = 1500,
          jobs: int = 1, taught: str | Path | None = None, max_unlabelled: float = 0.01, seed: int = 0,
          reader_params: dict[str, Any] | None = None, teach_missing: bool = True, log=print) -> Path:
    """Teach, fit and write the reader file; returns its path."""
    from isac_handwriting.strokes import is_held_out, load_characters
    from isac_handwriting.reading import reliability
    from isac_skill_writing.recognition import tess_channel_from_counts
    from isac_handwriting.reading import MIN_INK_POINTS, ink_strokes
    from isac_skill_writing.recognition._tesseract import TesseractRecogniser

    t0 = time.time()
    digits = [d for d in load_characters(data) if not is_held_out(d.writer)
              and sum(len(s) for s in d.strokes) >= MIN_INK_POINTS]
    if any(fold_of(d.writer) < 0 for d in digits):
        raise RuntimeError("build_reader: a held-out writer reached the training set")
    taught_path = Path(taught) if taught else None
    cached = load_taught(taught_path) if taught_path and taught_path.exists() else {}
    wanted = {d.id for d in digits}
    demos = {k: v for k, v in cached.items() if k in wanted}  # never a held-out writer's
    todo = [d for d in digits if d.id not in demos]
    if todo and not teach_missing:
        log(f"{len(todo)} digits not in {taught_path} left out (--no-teach)")
        digits = [d for d in digits if d.id in demos]
    elif todo:
        log(f"teaching {len(todo)} digits through the arm ({jobs} processes)")
        demos.update(teach_demonstrations(todo, jobs=jobs, log=log, save=(
            (lambda m: save_taught(taught_path, {**cached, **m})) if taught_path else None)))
    models = knowledge_models(demos, jobs=jobs)
    log(f"{len(models)} knowledge models learned ({time.time() - t0:.0f} s)")
    digits = [d for d in digits if d.id in models]
    y = np.array([int(d.label) for d in digits])
    writers = np.array([d.writer for d in digits])
    fold = np.array([fold_of(w) for w in writers])
    strokes = [ink_strokes(*models[d.id]) for d in digits]
    log(f"{len(digits)} knowledge models of {len(set(writers))} writers ({time.time() - t0:.0f} s)")

    rng = np.random.default_rng(seed)
    X = np.array([reader_features(s) for s in strokes])
    # each copy: an elastic distortion (if warp > 0), then a small affine change
    aug = [[jitter_strokes(warp_strokes(s, rng, strength=warp) if warp > 0 else s, rng, rotation=0.08 * jitter,
                           shear=0.12 * jitter, aspect=0.12 * jitter) for s in strokes] for _ in range(augment)]
    Xa = [np.array([reader_features(s) for s in A]) for A in aug]
    pen = [d.strokes_mm() for d in digits]
    if pen_paths:  # the writers' own pen paths, upright: the same digits as the arm did not draw them
        Xa.append(np.array([reader_features(s) for s in pen]))
    log(f"features {X.shape} x {1 + len(Xa)} ({time.time() - t0:.0f} s)")
    pics = None
    if cnn:
        from isac_handwriting.reading import ink_picture

        sources = [strokes] + aug[:cnn_copies] + ([pen] if pen_paths else [])
        pics = np.stack([np.array([ink_picture(s) for s in S]) for S in sources]).astype(np.float32)
        log(f"pictures {pics.shape} ({time.time() - t0:.0f} s)")
    del aug
    params = {"random_state": seed, **(reader_params or {})}

    # 2. out-of-fold reader and template evidence (folds in parallel: forked workers share the features)
    n_val = N_FOLDS if cross_fit else 1
    n_w = {w: int(n) for w, n in zip(*np.unique(writers, return_counts=True))}
    weight = np.array([n_w[w] for w in writers], float) ** -writer_balance
    _fold_state.update(X=X, Xa=Xa, y=y, fold=fold, weight=weight, params=params, models=models,
                       ids=[d.id for d in digits], pics=pics, cnn_epochs=cnn_epochs)
    lr = np.zeros((len(y), 10))
    lt = np.zeros((len(y), 10))
    lc = np.zeros((len(y), 10)) if cnn else None
    fold_readers, fold_nets = {}, {}
    import multiprocessing as mp

    with mp.get_context("fork").Pool(max(1, min(jobs, n_val + cross_fit))) as pool:
        # the shipped reader of a cross-fit (every fold) is trained beside the folds' own
        for f, lr_f, lt_f, lc_f, rd_f, nt_f in pool.imap_unordered(_fold, [None] * cross_fit + list(range(n_val))):
            if f is None:
                fold_readers["all"], fold_nets["all"] = rd_f, nt_f
                log(f"reader on every fold trained ({time.time() - t0:.0f} s)")
                continue
            te = fold == f
            lr[te], lt[te], fold_readers[f], fold_nets[f] = lr_f, lt_f, rd_f, nt_f
            if cnn:
                lc[te] = lc_f
            log(f"fold {f}: reader {(lr_f.argmax(1) == y[te]).mean():.4f} (mean over writers "
                f"{_writer_mean(lr_f.argmax(1) == y[te], writers[te]):.4f}), templates "
                f"{(lt_f.argmax(1) == y[te]).mean():.4f}"
                + (f", picture network {(lc_f.argmax(1) == y[te]).mean():.4f}" if cnn else "")
                + f" on {te.sum()} models of {len(set(writers[te]))} writers ({time.time() - t0:.0f} s)")
    _fold_state.clear()
    # from here on, only models read out of fold count (all of them when cross-fitting, else fold 0's)
    val = fold < n_val
    lr, lt, y_all, y = lr[val], lt[val], y, y[val]
    lc = lc[val] if cnn else None
    acc_reader, acc_template = float((lr.argmax(1) == y).mean()), float((lt.argmax(1) == y).mean())
    acc_cnn = float((lc.argmax(1) == y).mean()) if cnn else float("nan")

    # 4a. reader^w_r x templates^w_t x network^w_c (each member alone in the grid), temperature, threshold
    from isac_skill_writing.recognition import fit_combination

    fitted = fit_combination(lr, lt, y, log_p_cnn=lc, max_unlabelled=max_unlabelled)
    w_r, w_t, w_c = fitted["reader_weight"], fitted["template_weight"], fitted["cnn_weight"]
    T, acc_rt = fitted["temperature"], fitted["accuracy"]
    s0 = w_r * lr + w_t * lt + (w_c * lc if cnn else 0.0)
    wv = writers[val]
    two = fit_combination(lr, lt, y, max_unlabelled=max_unlabelled)  # reported: what the third member adds
    log(f"reader {acc_reader:.4f}, templates {acc_template:.4f}, picture network {acc_cnn:.4f}; reader^{w_r:.2f} x "
        f"templates^{w_t:.2f} x network^{w_c:.2f} {acc_rt:.4f} (temperature {T:.3f}; reader and templates alone "
        f"{two['accuracy']:.4f}); mean over writers: reader {_writer_mean(lr.argmax(1) == y, wv):.4f}, "
        f"combined {_writer_mean(s0.argmax(1) == y, wv):.4f}")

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
    # Tesseract is kept only where it helps beyond chance: McNemar's exact test on the models whose reading it
    # changed (b: made right, c: made wrong), one-sided p < 0.05. The search above picks the best of 68 settings
    # on ~1,000 models, so a gain of a model or two is what chance alone gives (the shipped build: +2 of 1,000,
    # and on the held-out writers the same setting was decisive 7 times, 2 right and 5 wrong)
    s_g = s0[sub] + np.where((conf0 < gate)[:, None], w_s * log_ch_cross, 0.0)
    made_right = int(((s_g.argmax(1) == ys) & (s0[sub].argmax(1) != ys)).sum())
    made_wrong = int(((s_g.argmax(1) != ys) & (s0[sub].argmax(1) == ys)).sum())
    from scipy.stats import binomtest

    p_tess = (binomtest(made_right, made_right + made_wrong, 0.5, alternative="greater").pvalue
              if made_right + made_wrong else 1.0)
    log(f"Tesseract gate {gate:.4f} (consulted on {-neg_share:.3f}), weight {w_s}: {acc_g:.4f} on the subset "
        f"against {(s0[sub].argmax(1) == ys).mean():.4f} without it ({made_right} made right, {made_wrong} made "
        f"wrong: McNemar p = {p_tess:.3f})")
    if p_tess >= 0.05:
        w_s = 0.0
        log("Tesseract's gain is within chance: not consulted (measured on every model by the benchmark)")
    if w_s == 0.0:
        gate = 0.0

    # 4c. threshold, calibration figures and the never-worse rule (on the folds; Tesseract where measured)
    lp = _softmax_log(s0 / T)
    acc_comb = float((lp.argmax(1) == y).mean())
    members = {"reader": acc_reader, "templates": acc_template, **({"picture network": acc_cnn} if cnn else {})}
    if acc_comb < max(members.values()):  # by the grid above this cannot happen; kept as the rule itself
        raise RuntimeError(f"build_reader: the combination ({acc_comb:.4f}) loses to a member {members}")
    threshold = fitted["threshold"]
    conf = np.exp(lp).max(1)
    rel = reliability(conf, lp.argmax(1) == y)
    labelled = conf >= threshold
    per_class = [float((lp.argmax(1)[y == c] == c).mean()) for c in range(10)]
    log(f"combined {acc_comb:.4f} (per class {min(per_class):.3f}-{max(per_class):.3f}); threshold "
        f"{threshold:.4f}: unlabelled {1 - labelled.mean():.4f}, right among labelled "
        f"{(lp.argmax(1) == y)[labelled].mean():.4f}; ECE {rel['ece']:.4f}")

    # 5. the shipped reader: every non-held-out writer when cross-fitting, else the one the figures are of
    if cross_fit:
        reader, net = fold_readers["all"], fold_nets["all"]
        trained_on = sorted(set(writers))
    else:
        reader, net = fold_readers[0], fold_nets[0]
        trained_on = sorted(set(writers[fold != 0]))
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    reader.save(out, picture_net=net, writers=np.array(trained_on), cross_fit=np.bool_(cross_fit),
                template_weight=np.float64(w_t), reader_weight=np.float64(w_r), cnn_weight=np.float64(w_c),
                temperature=np.float64(T), tess_weight=np.float64(w_s), tess_gate=np.float64(gate),
                tess_channel=channel, tess_counts=counts, threshold=np.float64(threshold),
                tess_made_right=np.int64(made_right), tess_made_wrong=np.int64(made_wrong), tess_p=np.float64(p_tess),
                val_accuracy_reader=np.float64(acc_reader), val_accuracy_template=np.float64(acc_template),
                val_accuracy_reader_template=np.float64(two["accuracy"]), val_accuracy_combined=np.float64(acc_comb),
                val_accuracy_cnn=np.float64(acc_cnn), warp=np.float64(warp), cnn_copies=np.int64(cnn_copies if cnn else 0),
                cnn_epochs=np.int64(cnn_epochs),
                val_writer_mean_reader=np.float64(_writer_mean(lr.argmax(1) == y, wv)),
                val_writer_mean_combined=np.float64(_writer_mean(lp.argmax(1) == y, wv)),
                val_accuracy_tesseract=np.float64(acc_tess), val_per_class=np.array(per_class),
                val_reliability_accuracy=np.array(rel["accuracy"]), val_reliability_count=np.array(rel["count"]),
                val_ece=np.float64(rel["ece"]), n_models=np.int64(len(y_all)), n_validation=np.int64(len(y)),
                augment=np.int64(augment), jitter=np.float64(jitter), writer_balance=np.float64(writer_balance),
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
    ap.add_argument("--augment", type=int, default=AUGMENT, help="jittered copies of each training model")
    ap.add_argument("--jitter", type=float, default=JITTER, help="strength of the jitter: 1 sd of rotation 0.08 rad, "
                    "shear 0.12 and log aspect 0.12, times this")
    ap.add_argument("--warp", type=float, default=WARP, help="elastic distortion of each jittered copy: 1 sd of its "
                    "displacements, a share of the ink's size (0: affine jitter only)")
    ap.add_argument("--no-cnn", action="store_true", help="no picture network: reader and templates only")
    ap.add_argument("--cnn-copies", type=int, default=CNN_COPIES, help="jittered copies the picture network trains on")
    ap.add_argument("--cnn-epochs", type=int, default=CNN_EPOCHS, help="the picture network's epochs")
    ap.add_argument("--writer-balance", type=float, default=WRITER_BALANCE,
                    help="weigh each training digit by n ** -this, n its writer's digits (0: digits alike, 1: writers "
                         "alike)")
    ap.add_argument("--single-split", action="store_true",
                    help="validate on fold 0 only and ship the reader trained on the other three folds (a quarter "
                         "of the work of cross-fitting the four folds and refitting on all)")
    ap.add_argument("--no-pen-paths", action="store_true", help="train on the knowledge models only, not also on "
                    "the writers' own pen paths")
    ap.add_argument("--n-tess", type=int, default=1500, help="models read by Tesseract for its channel and gate")
    ap.add_argument("--jobs", type=int, default=1, help="processes teaching through the arm and fitting the folds")
    ap.add_argument("--taught", default=None, help="npz of demonstrations taught through the arm: read if there "
                    "(digits in it are not taught again), else written as they are taught")
    ap.add_argument("--no-teach", action="store_true", help="use only the digits found in --taught")
    ap.add_argument("--max-unlabelled", type=float, default=0.01)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    build(a.data, a.out, augment=a.augment, jitter=a.jitter, pen_paths=not a.no_pen_paths,
          writer_balance=a.writer_balance, warp=a.warp, cnn=not a.no_cnn, cnn_copies=a.cnn_copies,
          cnn_epochs=a.cnn_epochs, cross_fit=not a.single_split,
          n_tess=a.n_tess, jobs=a.jobs, taught=a.taught, teach_missing=not a.no_teach, max_unlabelled=a.max_unlabelled, seed=a.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
