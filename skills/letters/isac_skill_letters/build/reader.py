"""Build the letter reader from the shared letters: the writers' pen paths and knowledge models taught THROUGH THE ARM.

Usage (the shipped file; teaching through the arm is most of the time, ~0.35 s of CPU a letter, and ``--cache``
keeps what was taught and the features for the next run)::

    OPENBLAS_NUM_THREADS=1 nice -n 10 python -m isac_skill_letters.build.reader --data ../shared/data \\
        --per-label 30 --jobs 2 --cache /tmp/letters

Every letter of the writers that are NOT held out (``sha1(writer) % 5 != 0``; the held-out ones are what
``isac bench letters-labelling`` tests on, refused here and checked absent before anything is written):

1. the writers' own pen paths, all of them, described by the writing skill's
   :func:`~isac_handwriting.reading.reader_features`;
2. ``--per-label`` letters of each of the 52 (at most two a writer) taught through the simulated arm, as a
   demonstration is (:func:`isac_handwriting.build.taught.teach_demonstrations`), and their
   knowledge models learned with the arm calibration (what the skill's ``learn`` makes of them), with
   ``--augment`` affinely jittered copies;
3. ``--pen-jitter`` jittered copies of every training writer's pen path (:func:`jittered_pen_features`: an
   affine change, sometimes another stroke order or a stroke drawn the other way, as writers vary them);
4. those writers split writer-disjoint (:func:`~isac_handwriting.build.taught.fold_of`): folds 1-3
   train the reader (the networks and the SVM), fold 0's knowledge models fit its temperature (likelihood) and
   its threshold (at most ``--max-unlabelled`` of them left unlabelled) and give the validation figures the file
   records, the networks' and the SVM's alone beside the mixture's.

``--networks FILE`` takes the networks of an earlier file instead of training them again (the SVM is trained):
that file must have been built so, on folds 1-3 of the same writers, and its writers are checked to be among
this build's.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from isac_skill_letters.reader import DEFAULT_LETTER_READER, LetterReader

__all__ = ["arm_features", "build", "fit_temperature", "jittered_pen_features", "main", "pen_features", "taught_sample"]


def pen_features(paths: Sequence[Path], cache: Path | None, log=print) -> dict[str, np.ndarray]:
    """Features of every letter's own pen path (held-out writers' included: the caller leaves them out)."""
    from isac_handwriting.strokes import load_characters
    from isac_handwriting.reading import MIN_INK_POINTS, reader_features

    f = cache / "pen-features.npz" if cache else None
    if f is not None and f.exists():
        with np.load(f, allow_pickle=False) as z:
            return {k: z[k] for k in z.files}
    X, y, w, ids = [], [], [], []
    for p in paths:
        t0 = time.time()
        for d in load_characters(p):
            if sum(len(s) for s in d.strokes) >= MIN_INK_POINTS:
                X.append(reader_features(d.strokes_mm()).astype(np.float32))
                y.append(d.label), w.append(d.writer), ids.append(d.id)
        log(f"pen paths of {p.name}: {len(X)} letters so far ({time.time() - t0:.0f} s)")
    out = {"X": np.array(X), "y": np.array(y), "writer": np.array(w), "id": np.array(ids)}
    if f is not None:
        np.savez(f, **out)
    return out


def _jitter(strokes: list[np.ndarray], rng: np.random.Generator) -> list[np.ndarray]:
    """An affine change of the ink, and now and then another order of its strokes or one drawn the other way:
    the reader's path features follow the order of writing, which writers vary more than the shape."""
    from isac_handwriting.reading import jitter_strokes

    s = jitter_strokes([np.asarray(x, float) for x in strokes], rng)
    if len(s) > 1 and rng.random() < 0.25:
        s = [s[k] for k in rng.permutation(len(s))]
    return [x[::-1] if rng.random() < 0.15 else x for x in s]


def jittered_pen_features(paths: Sequence[Path], ids: np.ndarray, copies: int, cache: Path | None, *, seed: int = 7,
                          log=print) -> np.ndarray:
    """Features of ``copies`` jittered copies of the pen paths ``ids``, of shape (copies, len(ids), d)."""
    from isac_handwriting.strokes import load_characters
    from isac_handwriting.reading import reader_features

    f = cache / f"pen-jitter-{copies}.npz" if cache else None
    if f is not None and f.exists():
        with np.load(f, allow_pickle=False) as z:
            if np.array_equal(z["id"], ids) and int(z["seed"]) == seed:
                return z["X"]
    want = set(ids.tolist())
    strokes = {d.id: d.strokes_mm() for p in paths for d in load_characters(p) if d.id in want}
    rng = np.random.default_rng(seed)
    t0 = time.time()
    X = None
    for n, i in enumerate(ids):
        for c in range(copies):
            x = reader_features(_jitter(strokes[i], rng)).astype(np.float32)
            if X is None:
                X = np.zeros((copies, len(ids), len(x)), np.float32)
            X[c, n] = x
        if n and n % 5000 == 0:
            log(f"jittered copies of {n} of {len(ids)} pen paths ({time.time() - t0:.0f} s)")
    X = X if X is not None else np.zeros((copies, 0, 0), np.float32)
    if f is not None:
        np.savez(f, X=X, id=ids, seed=np.array(seed))
    return X


def taught_sample(paths: Sequence[Path], *, held_out: bool, per_label: int, seed: int = 0, cap: int = 2) -> list[Any]:
    """``per_label`` letters of each label (at most ``cap`` a writer), of held-out writers or of the others."""
    from isac_handwriting.strokes import is_held_out, load_characters
    from isac_handwriting.reading import MIN_INK_POINTS

    out = []
    for k, p in enumerate(paths):
        rng = np.random.default_rng(seed + 1 + k)
        by: dict[str, list[Any]] = {}
        for d in load_characters(p):
            if is_held_out(d.writer) == held_out and sum(len(s) for s in d.strokes) >= MIN_INK_POINTS:
                by.setdefault(d.label, []).append(d)
        for label in sorted(by):
            taken: dict[str, int] = {}
            for i in rng.permutation(len(by[label])):
                d = by[label][i]
                if sum(taken.values()) >= per_label:
                    break
                if taken.get(d.writer, 0) < cap:
                    taken[d.writer] = taken.get(d.writer, 0) + 1
                    out.append(d)
    return out


def arm_features(letters: list[Any], taught_file: Path, *, jobs: int, augment: int = 0, seed: int = 0,
                 log=print) -> dict[str, np.ndarray]:
    """Knowledge models of ``letters`` taught through the arm (taught now unless ``taught_file`` has them),
    their features and ``augment`` jittered copies' (``Xa`` of shape (augment, n, d))."""
    from isac_handwriting.reading import ink_strokes, jitter_strokes, reader_features
    from isac_handwriting.build.taught import knowledge_models, load_taught, save_taught, teach_demonstrations

    from isac_handwriting.strokes import character_from_record

    from isac_skill_letters.teacher import paced

    taught = load_taught(taught_file) if taught_file.exists() else {}
    # as the letter teacher guides the arm: no faster than a person would (see teacher.paced)
    todo = [character_from_record(paced(d.to_record()), d.id) for d in letters if d.id not in taught]
    if todo:
        log(f"teaching {len(todo)} letters through the arm ({jobs} processes)")
        taught.update(teach_demonstrations(todo, jobs=jobs, every=200, log=log,
                                           save=lambda m: save_taught(taught_file, {**taught, **m})))
        save_taught(taught_file, taught)
    wanted = {d.id: d for d in letters}
    models = knowledge_models({k: v for k, v in taught.items() if k in wanted}, jobs=jobs)
    rng = np.random.default_rng(seed)
    X, Xa, y, w, ids = [], [], [], [], []
    for k, (Y, c) in models.items():
        try:
            strokes = ink_strokes(Y, c)
        except ValueError:
            continue
        X.append(reader_features(strokes))
        Xa.append([reader_features(jitter_strokes(strokes, rng)) for _ in range(augment)])
        y.append(wanted[k].label), w.append(wanted[k].writer), ids.append(k)
    n, d = len(X), len(X[0]) if X else 0
    return {"X": np.array(X), "Xa": np.array(Xa).reshape(n, augment, d).transpose(1, 0, 2), "y": np.array(y),
            "writer": np.array(w), "id": np.array(ids)}


def fit_temperature(scores: np.ndarray, y_idx: np.ndarray) -> float:
    """The temperature of largest likelihood of the true classes (log-scores of shape (n, k))."""
    best, best_nll = 1.0, np.inf
    for T in np.exp(np.linspace(np.log(0.3), np.log(5.0), 60)):
        s = scores / T
        s = s - s.max(1, keepdims=True)
        nll = -np.mean(s[np.arange(len(s)), y_idx] - np.log(np.exp(s).sum(1)))
        if nll < best_nll:
            best, best_nll = float(T), nll
    return best


def build(data: str | Path | None = None, out: str | Path = DEFAULT_LETTER_READER, *, per_label: int = 30,
          augment: int = 2, pen_jitter: int = 2, jobs: int = 1, cache: str | Path | None = None,
          max_unlabelled: float = 0.02, reader_params: dict[str, Any] | None = None, log=print) -> Path:
    """Teach, fit, calibrate and write the reader file; returns its path."""
    from isac_handwriting.strokes import is_held_out
    from isac_handwriting.build.taught import fold_of

    from isac_skill_letters.skill import LettersSkill
    from .subset import letter_files

    t0 = time.time()
    paths = letter_files(data)
    cache_dir = Path(cache) if cache else None
    if cache_dir:
        cache_dir.mkdir(parents=True, exist_ok=True)
    pen = pen_features(paths, cache_dir, log)
    keep = np.array([not is_held_out(w) for w in pen["writer"]])
    pen = {k: v[keep] for k, v in pen.items()}
    letters = taught_sample(paths, held_out=False, per_label=per_label)
    arm = arm_features(letters, (cache_dir or Path(".")) / "taught-train-paced.npz", jobs=jobs, augment=augment, log=log)
    writers = set(pen["writer"].tolist()) | set(arm["writer"].tolist())
    if any(is_held_out(w) for w in writers):
        raise RuntimeError("build_reader: a held-out writer reached the training set")
    pen_fold = np.array([fold_of(w) for w in pen["writer"]])
    arm_fold = np.array([fold_of(w) for w in arm["writer"]])
    tr_p, tr_a, va = pen_fold != 0, arm_fold != 0, arm_fold == 0
    Xj = jittered_pen_features(paths, pen["id"][tr_p], pen_jitter, cache_dir, log=log) if pen_jitter else []
    X = np.vstack([pen["X"][tr_p], arm["X"][tr_a]] + [A[tr_a] for A in arm["Xa"]] + list(Xj))
    y = np.concatenate([pen["y"][tr_p]] + [arm["y"][tr_a]] * (1 + len(arm["Xa"])) + [pen["y"][tr_p]] * len(Xj))
    groups = np.concatenate([pen["writer"][tr_p]] + [arm["writer"][tr_a]] * (1 + len(arm["Xa"]))
                            + [pen["writer"][tr_p]] * len(Xj))
    log(f"fitting the reader on {len(y)} examples ({int(tr_p.sum())} pen paths x {1 + len(Xj)}, {int(tr_a.sum())} "
        f"arm models x {1 + len(arm['Xa'])}) of {len(set(groups.tolist()))} writers")
    params = dict(reader_params or {})
    if params.get("networks"):
        seen = LetterReader.load(params["networks"]).training_writers
        if not seen or not seen <= writers:
            raise RuntimeError(f"build_reader: the networks of {params['networks']} were trained on other writers")
    reader = LetterReader(**params).fit(X, y, groups=groups)
    # calibration, on fold 0's knowledge models (writers the reader never saw)
    idx = {c: i for i, c in enumerate(reader.classes_)}
    yv = np.array([idx[c] for c in arm["y"][va]])
    reader.temperature = fit_temperature(reader._scores(arm["X"][va]), yv)
    skill = LettersSkill({"threshold": 0.0})
    skill._reader = reader
    P = reader.predict_proba(arm["X"][va])
    conf = np.array([skill.label_of(skill._reading(p))[1] for p in P])
    reader.threshold = float(np.quantile(conf, max_unlabelled)) if len(conf) else 0.5
    truth = arm["y"][va]
    upper = np.char.isupper(truth.astype(str))
    nets, svm = reader.member_proba(arm["X"][va])
    figures = {}
    for kind, Pk in (("", P), ("networks_", nets), ("svm_", svm if reader.svms_ else None)):
        if Pk is None:
            continue
        pred = reader.classes_[Pk.argmax(1)]
        for name, m in (("upper", upper), ("lower", ~upper)):
            figures[f"{kind}{name}_exact"] = float(np.mean(pred[m] == truth[m])) if m.any() else float("nan")
            figures[f"{kind}{name}_either_case"] = float(np.mean(np.char.lower(pred[m]) == np.char.lower(truth[m]))) \
                if m.any() else float("nan")
    figures["unlabelled"] = float(np.mean(conf < reader.threshold))
    log(f"validation (fold 0, {int(va.sum())} knowledge models through the arm): " +
        ", ".join(f"{k} {v:.3f}" for k, v in figures.items()) + f"; temperature {reader.temperature:.2f}, "
        f"threshold {reader.threshold:.3f}")
    path = reader.save(out, writers=np.array(sorted(writers)), validation=np.array(list(figures.values())),
                       validation_names=np.array(list(figures)), n_train=np.array(len(y)))
    log(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB) in {time.time() - t0:.0f} s")
    return path


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m isac_skill_letters.build.reader")
    ap.add_argument("--data", type=Path, default=None, help="folder of the shared letter files (default: found)")
    ap.add_argument("--out", type=Path, default=DEFAULT_LETTER_READER)
    ap.add_argument("--per-label", type=int, default=30, help="letters of each label taught through the arm")
    ap.add_argument("--augment", type=int, default=2)
    ap.add_argument("--pen-jitter", type=int, default=2,
                    help="jittered copies of every training pen path (affine, stroke order and direction)")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--cache", type=Path, default=None, help="folder that keeps what was taught and the features")
    ap.add_argument("--hidden", type=int, default=384)
    ap.add_argument("--members", type=int, default=2)
    ap.add_argument("--epochs", type=int, default=40)
    ap.add_argument("--svm-c", type=float, default=10.0, help="the SVM's penalty (0: networks only)")
    ap.add_argument("--svm-dims", type=int, default=100, help="PCA components the SVM reads")
    ap.add_argument("--svm-weight", type=float, default=0.7, help="the SVM's share of the mixture")
    ap.add_argument("--networks", type=Path, default=None,
                    help="take the networks of this reader file (built on folds 1-3 of the same writers)")
    args = ap.parse_args(argv)
    if args.pen_jitter < 0:
        ap.error(f"--pen-jitter must be 0 or more, got {args.pen_jitter}")
    if args.networks is not None and not args.networks.is_file():
        ap.error(f"--networks {args.networks}: no such file")
    build(args.data, args.out, per_label=args.per_label, augment=args.augment, pen_jitter=args.pen_jitter,
          jobs=args.jobs, cache=args.cache,
          reader_params={"hidden": args.hidden, "n_members": args.members, "max_iter": args.epochs,
                         "svm_C": args.svm_c, "svm_dims": args.svm_dims, "svm_weight": args.svm_weight,
                         "networks": str(args.networks) if args.networks else None})
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
