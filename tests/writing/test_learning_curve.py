"""`isac bench learning-curve` on the shipped fixture: the accuracy it reports is that of a reader trained on
the first n demonstrations of whole writers, labelling writers it never saw; its plot says what is drawn."""

from __future__ import annotations

import numpy as np
import pytest

from digit_data import FIXTURE


@pytest.fixture(scope="module")
def curve():
    from isac_skill_writing.bench.learning_curve import bench_learning_curve

    return bench_learning_curve(FIXTURE, sizes=(10, 20), repeats=2, readers=("picture reader",), seed=3)


def test_curve_trains_on_whole_writers_and_labels_unseen_ones(curve):
    from isac_handwriting.reading.picture import PictureReader
    from isac_handwriting.strokes import load_characters
    from isac_skill_writing.bench.learning_curve import _features, _orders, _split

    # the fixture's five writers are all held out: four train, the fifth is labelled
    assert curve["split"].startswith("no development writers") and curve["train_writers"] == 4
    assert (curve["n_train_pool"], curve["n_test"], curve["test_writers"]) == (40, 10, 1)
    c = curve["readers"]["picture reader"]
    assert c["demonstrations"] == [10, 20, 40] and c["writers_mean"] == [1.0, 2.0, 4.0]
    # each value is what it claims: the reader fitted on that prefix, scored on the unseen writer
    ds = load_characters(FIXTURE)
    X, y = _features(ds, ("picture reader",))["picture reader"], np.array([d.label for d in ds])
    writers = np.array([d.writer for d in ds])
    train, _ = _split(writers)
    for k, order in enumerate(_orders(train, writers, 2, 3)):
        assert len(set(writers[order[:10]])) == 1  # a prefix is whole writers
        right = PictureReader().fit(X[order[:20]], y[order[:20]]).predict(X[~train]) == y[~train]
        assert c["accuracy"][1][k] == pytest.approx(right.mean())
    assert c["accuracy_mean"][2] == pytest.approx(np.mean(c["accuracy"][2]))


def test_curve_plot_and_table_say_what_they_show(curve):
    pytest.importorskip("matplotlib")
    from isac_skill_writing.bench.learning_curve import plot, rows

    ax = plot(curve).axes[0]
    assert ax.get_xscale() == "log" and ax.get_xlabel().startswith("demonstrations taught")
    assert "unseen writers" in ax.get_ylabel()
    assert [t.get_text() for t in ax.get_legend().get_texts()][0] == "picture reader"
    table = rows(curve)
    assert any(f.startswith("picture reader: 40 demonstrations (4.0 writers)") for f, _, _ in table)


def test_bad_sizes_and_readers_are_refused_in_one_line():
    from isac_skill_writing.bench.learning_curve import bench_learning_curve

    with pytest.raises(ValueError, match="readers must be some of"):
        bench_learning_curve(FIXTURE, readers=("oracle",))
    with pytest.raises(ValueError, match="every size >= 10"):
        bench_learning_curve(FIXTURE, sizes=(5,))
