"""``isac bench learning-curve``: how labelling improves as more is taught, on writers never seen.

What "as more is taught" can mean with today's recognisers. The robot labels a demonstration with readers trained
before it starts (the digit reader's networks, the picture network, the templates, Tesseract); teaching it one
more digit adds a behaviour model to its memory, not a training example to those readers, so its labelling of the
next demonstration does not change. What does grow with the demonstrations taught is what the *writer-independent
readers* are trained on. This bench measures that, as scikit-learn's ``learning_curve`` does (it runs it): each
reader is trained on the first n demonstrations of the development writers, taken writer by writer in a random
order of writers (so a prefix is a few whole writers, not a few digits of every writer), and labels every digit of
the held-out writers (``sha1(writer) % 5 == 0``: the split of :func:`isac_handwriting.strokes.is_held_out`, the
writers ``isac bench labelling`` tests on), for several orders of writers (``repeats``).

The readers, as the skill and the benches build them:

- the digit reader (:class:`~isac_skill_writing.recognition.DigitReader`, its default parameters) on the reader
  features of the ink, trained for at least ``min_updates`` mini-batch updates (40 epochs of 50 digits are 40
  updates: a small training set would otherwise measure an unfinished fit, not too few demonstrations);
- the picture reader (:class:`~isac_handwriting.reading.PictureReader`, the writing bench's second reader: an SVM on
  gradient histograms of the 28 x 28 picture).

What it does not measure: both read the writers' own pen paths (the shared data's strokes), not knowledge models
taught through the arm (the shipped reader is trained on those too: teaching 8,000 digits through the arm is an
hour); no combination, no templates, no Tesseract (which learns nothing); no confidence threshold (every digit
gets the reader's best guess).

With the shipped fixture (all five of its writers are held out) the split is writer-disjoint within the file
instead: the writers the held-out rule would keep, else the first four writers by name train and the others test.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Annotated, Any, Optional

import numpy as np
import typer

__all__ = ["DEFAULT_SIZES", "READERS", "bench_learning_curve", "learning_curve_cmd", "plot", "plots", "rows"]

#: demonstrations taught (training digits), before the whole development set
DEFAULT_SIZES = (50, 100, 200, 500, 1000, 2000, 4000)
READERS = ("digit reader", "picture reader")


def _split(writers: np.ndarray) -> tuple[np.ndarray, str]:
    """Which digits train (True) and which test: development vs held-out writers, or (a file of held-out
    writers only, the fixture) the first four writers by name vs the rest."""
    from isac_handwriting.strokes import is_held_out

    held = np.array([is_held_out(w) for w in writers])
    if held.any() and (~held).any():
        return ~held, "development writers train, held-out writers (sha1(writer) % 5 == 0) test"
    names = sorted(set(writers))
    if len(names) < 2:
        raise ValueError(f"a learning curve needs digits of two writers at least; the data has {len(names)}")
    first = set(names[:min(4, len(names) - 1)])
    return np.array([w in first for w in writers]), (f"no development writers in the file: writers "
                                                     f"{', '.join(sorted(first))} train, the others test")


def _orders(train: np.ndarray, writers: np.ndarray, repeats: int, seed: int) -> list[np.ndarray]:
    """For each repeat, the training digits' indices writer by writer (writers in a random order, each writer's
    digits shuffled): a prefix of it is whole writers."""
    rng = np.random.default_rng(seed)
    idx = np.flatnonzero(train)
    names = np.unique(writers[idx])
    out = []
    for _ in range(repeats):
        order = []
        for w in rng.permutation(names):
            order.extend(rng.permutation(idx[writers[idx] == w]).tolist())
        out.append(np.array(order))
    return out


def _features(digits: list[Any], readers: tuple[str, ...]) -> dict[str, np.ndarray]:
    from isac_handwriting.reading import reader_features

    out = {}
    strokes = [d.strokes_mm() for d in digits]
    if "digit reader" in readers:
        out["digit reader"] = np.array([reader_features(s) for s in strokes])
    if "picture reader" in readers:
        import tempfile

        from isac_handwriting.reading.picture import picture_of

        with tempfile.TemporaryDirectory() as work:
            pics = []
            for s in strokes:
                # at the size the arm writes (40 mm by the larger side), as the writing bench draws them
                pts = np.concatenate(s)
                k = 40.0 / max(float(np.ptp(pts[:, 1])), float(np.ptp(pts[:, 0])), 1.0)
                pics.append(picture_of([x * k for x in s], workdir=work).ravel())
        out["picture reader"] = np.array(pics)
    return out


def _estimator(name: str, min_updates: int, seed: int) -> Any:
    if name == "digit reader":
        from ._curve_reader import DigitReaderUpdates  # scikit-learn: not at import (isac --help lists this verb)

        return DigitReaderUpdates(min_updates=min_updates, random_state=seed)
    from isac_handwriting.reading.picture import PictureReader

    return PictureReader()


def bench_learning_curve(data: str | Path | None = None, *, sizes: tuple[int, ...] = DEFAULT_SIZES,
                         repeats: int = 2, readers: tuple[str, ...] = READERS, min_updates: int = 400,
                         seed: int = 0, jobs: int = 1, limit_test: int | None = None) -> dict[str, Any]:
    """Accuracy on the test writers of each reader trained on ``sizes`` demonstrations (and on all), JSON-able.

    ``data``: a file of the shared format (default the shared UNIPEN digits, else the shipped fixture)."""
    from sklearn.model_selection import learning_curve

    from isac_handwriting.reading import MIN_INK_POINTS
    from isac_handwriting.strokes import load_characters, shared_data_file

    unknown = set(readers) - set(READERS)
    if unknown or not readers:
        raise ValueError(f"readers must be some of {list(READERS)}; got {list(readers)}")
    if repeats < 1 or any(int(n) < 10 for n in sizes):
        raise ValueError(f"repeats must be >= 1 and every size >= 10; got repeats={repeats}, sizes={list(sizes)}")
    t0 = time.time()
    path = Path(data) if data is not None else shared_data_file()
    digits = [d for d in load_characters(path) if d.label in "0123456789" and len(d.label) == 1
              and sum(len(s) for s in d.strokes) >= MIN_INK_POINTS]
    if not digits:
        raise ValueError(f"{path or 'the shipped fixture'}: no digits 0-9")
    writers = np.array([d.writer for d in digits])
    y = np.array([d.label for d in digits])
    train, split = _split(writers)
    test = np.flatnonzero(~train)
    if limit_test is not None and len(test) > limit_test:
        test = np.sort(np.random.default_rng(seed).permutation(test)[:limit_test])
    keep = np.flatnonzero(train)
    n_pool = len(keep)
    orders = _orders(train, writers, repeats, seed)
    sizes_abs = sorted({int(n) for n in sizes if int(n) < n_pool} | {n_pool})
    feats = _features(digits, tuple(readers))
    t_feat = time.time() - t0
    out: dict[str, Any] = {
        "data": str(path) if path else "the shipped fixture", "split": split, "n_train_pool": n_pool,
        "train_writers": int(len(set(writers[keep]))), "n_test": int(len(test)),
        "test_writers": int(len(set(writers[test]))), "repeats": repeats, "min_updates": min_updates,
        "features_s": t_feat, "readers": {}}
    for name in readers:
        t = time.time()
        X = feats[name]
        cv = [(o, test) for o in orders]
        n_abs, _, scores = learning_curve(_estimator(name, min_updates, seed), X, y, train_sizes=sizes_abs, cv=cv,
                                          scoring="accuracy", shuffle=False, error_score=np.nan, n_jobs=jobs)
        n_writers = [[int(len(set(writers[o[:n]]))) for o in orders] for n in n_abs]
        out["readers"][name] = {
            "demonstrations": [int(n) for n in n_abs],
            "writers_mean": [float(np.mean(w)) for w in n_writers],
            "accuracy": scores.tolist(),  # (sizes, repeats): NaN where a training prefix lacked a digit
            "accuracy_mean": [float(np.nanmean(s)) if np.isfinite(s).any() else None for s in scores],
            "accuracy_sd": [float(np.nanstd(s)) if np.isfinite(s).any() else None for s in scores],
            "seconds": time.time() - t}
    out["seconds"] = time.time() - t0
    out["load_average"] = list(os.getloadavg())
    return out


def rows(r: dict[str, Any]) -> list[tuple[str, str, str]]:
    """The table: accuracy on the test writers against demonstrations taught, for each reader."""
    out = [("data", f"{r['data']}", ""),
           ("split", f"{r['split']}: {r['n_train_pool']} digits of {r['train_writers']} writers to teach from, "
                     f"{r['n_test']} digits of {r['test_writers']} writers to label", "")]
    for name, c in r["readers"].items():
        for n, w, m, sd in zip(c["demonstrations"], c["writers_mean"], c["accuracy_mean"], c["accuracy_sd"]):
            acc = "- (a digit missing from every training set)" if m is None else \
                f"{m:.1%} ± {sd:.1%}" if r["repeats"] > 1 else f"{m:.1%}"
            out.append((f"{name}: {n} demonstrations ({w:.1f} writers)", acc, ""))
    return out


def plot(r: dict[str, Any]) -> Any:
    """Accuracy on the test writers against demonstrations taught (log scale), mean and spread over repeats."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6.5, 4.2))
    for (name, c), colour in zip(r["readers"].items(), ("tab:blue", "tab:orange")):
        n = np.asarray(c["demonstrations"], float)
        m = np.array([np.nan if v is None else v for v in c["accuracy_mean"]])
        sd = np.array([np.nan if v is None else v for v in c["accuracy_sd"]])
        ax.plot(n, 100 * m, "o-", color=colour, label=name)
        if r["repeats"] > 1:
            ax.fill_between(n, 100 * (m - sd), 100 * (m + sd), color=colour, alpha=0.2,
                            label=f"{name}: ± 1 sd over {r['repeats']} orders of writers")
        for x, a, w in zip(n[-1:], m[-1:], c["writers_mean"][-1:]):
            ax.annotate(f"{w:.0f} writers", (x, 100 * a), textcoords="offset points", xytext=(-10, -14),
                        ha="right", fontsize=7, color=colour)
    ax.set_xscale("log")
    ax.set_xlabel("demonstrations taught (training digits, whole writers first)")
    ax.set_ylabel(f"labelled right, % of {r['n_test']} digits\nof {r['test_writers']} unseen writers")
    ax.set_title("Labelling as more is taught (writer-independent readers)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return fig


def plots(r: dict[str, Any]) -> dict[str, Any]:
    """:func:`plot` by name, as a :class:`~isac_arch.bench.registry.Benchmark`'s ``plots`` gives them."""
    return {"learning_curve": plot(r)}


def learning_curve_cmd(
    data: Annotated[Optional[Path], typer.Option(help="Digits in the shared format (default: ../shared/data or "
                                                     "$ISAC_UNIPEN, else the shipped fixture)")] = None,
    sizes: Annotated[str, typer.Option(help="Comma-separated numbers of demonstrations to train on (and all)")]
        = ",".join(map(str, DEFAULT_SIZES)),
    repeats: Annotated[int, typer.Option(help="Orders of writers drawn (mean and spread)")] = 2,
    readers: Annotated[str, typer.Option(help="Comma-separated: digit reader, picture reader")] = ",".join(READERS),
    min_updates: Annotated[int, typer.Option(help="The digit reader's least number of mini-batch updates")] = 400,
    seed: Annotated[int, typer.Option(help="Seed of the orders of writers")] = 0,
    jobs: Annotated[int, typer.Option(help="Training sets fitted at once (processes)")] = 1,
    limit_test: Annotated[Optional[int], typer.Option(help="Label at most this many test digits (random)")] = None,
    plot_path: Annotated[Optional[Path], typer.Option("--plot", help="Write the curve to this PNG file")] = None,
    json_: Annotated[bool, typer.Option("--json", help="Print the result as JSON")] = False,
) -> None:
    """Labelling accuracy on unseen writers against demonstrations taught: the writer-independent readers
    trained on growing numbers of the development writers' digits (scikit-learn's learning_curve)."""
    from isac_arch.cli.bench import report
    from isac_arch.cli.common import fail

    try:
        size_list = tuple(int(s) for s in sizes.split(",") if s.strip())
    except ValueError:
        fail(f"--sizes must be comma-separated whole numbers; got {sizes!r}", code=2)
    names = tuple(s.strip() for s in readers.split(",") if s.strip())
    if data is not None and not data.is_file():
        fail(f"--data {data}: no such file", code=2)
    try:
        r = bench_learning_curve(data, sizes=size_list, repeats=repeats, readers=names, min_updates=min_updates,
                                 seed=seed, jobs=jobs, limit_test=limit_test)
    except ValueError as exc:
        fail(str(exc), code=2)
    if plot_path is not None:
        from isac_handwriting.figures import save_figure

        r["plot"] = str(save_figure(plot(r), plot_path))
    la = r["load_average"]
    report(f"learning curve: labelling unseen writers as more is taught ({r['seconds']:.0f} s, load average "
           f"{la[0]:.2f} {la[1]:.2f} {la[2]:.2f})", r, rows(r), json_)
