"""The digit reader: its features, the estimator's contract, and the shipped file."""

from __future__ import annotations

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError

from isac_skill_writing.recognition import DEFAULT_READER, DigitReader, Recogniser
from isac_handwriting.reading import N_READER_FEATURES, reader_features
from isac_handwriting.strokes import is_held_out, load_characters

from digit_data import FIXTURE  # 50 digits, one of each label from each of five held-out writers


@pytest.fixture(scope="module")
def fixture_digits():
    return [d for d in load_characters(FIXTURE) if sum(map(len, d.strokes_mm())) >= 5]


@pytest.fixture(scope="module")
def shipped():
    return DigitReader.load(DEFAULT_READER)


def test_features_do_not_depend_on_scale_or_offset(fixture_digits):
    for d in fixture_digits[:10]:
        f = reader_features(d.strokes_mm())
        assert f.shape == (N_READER_FEATURES,) and np.isfinite(f).all()
        moved = reader_features([s * 3.7 + np.array([120.0, -40.0]) for s in d.strokes_mm()])
        np.testing.assert_allclose(moved, f, atol=1e-6)


def test_features_keep_the_direction_of_writing(fixture_digits):
    # the same ink written the other way round is another description (a 6 is not a 9 written backwards)
    d = next(d for d in fixture_digits if d.label == "6" and len(d.strokes_mm()) == 1)
    back = reader_features([d.strokes_mm()[0][::-1]])
    assert np.abs(back - reader_features(d.strokes_mm())).max() > 0.1


def test_estimator_contract(fixture_digits):
    X = np.array([reader_features(d.strokes_mm()) for d in fixture_digits])
    y = np.array([int(d.label) for d in fixture_digits])
    with pytest.raises(NotFittedError, match="not fitted"):
        DigitReader().predict(X)
    with pytest.raises(ValueError, match=r"shape \(n, %d\)" % N_READER_FEATURES):
        DigitReader(hidden=8, max_iter=5).fit(X[:, :10], y)
    with pytest.raises(ValueError, match="hidden"):
        DigitReader(hidden=0).fit(X, y)
    with pytest.raises(ValueError, match="views"):
        DigitReader(views=("pixels",)).fit(X, y)
    with pytest.raises(ValueError, match="every digit 0-9"):
        DigitReader(hidden=8, max_iter=5).fit(X[y < 9], y[y < 9])
    small = DigitReader(hidden=16, views=("all", "picture"), max_iter=200)
    assert clone(small).get_params() == small.get_params()
    small.fit(X, y)
    assert small.predict_proba(X).shape == (len(X), 10)
    np.testing.assert_allclose(small.predict_proba(X).sum(1), 1.0, atol=1e-6)
    assert (small.predict(X) == y).mean() > 0.9  # it can at least learn what it was shown


def test_save_and_load_read_the_same(fixture_digits, tmp_path):
    X = np.array([reader_features(d.strokes_mm()) for d in fixture_digits])
    y = np.array([int(d.label) for d in fixture_digits])
    rd = DigitReader(hidden=16, views=("all", "picture"), max_iter=100).fit(X, y)
    path = rd.save(tmp_path / "reader.npz", writers=np.array(["a/b"]))
    back = DigitReader.load(path)
    assert back.training_writers == {"a/b"} and back.get_params() == rd.get_params()
    # weights are stored as float16: the same reading, probabilities to about 1e-2
    np.testing.assert_allclose(back.predict_proba(X), rd.predict_proba(X), atol=2e-2)
    with pytest.raises(FileNotFoundError, match="build.reader"):
        DigitReader.load(tmp_path / "missing.npz")


def test_shipped_reader_never_saw_a_held_out_writer_and_is_small(shipped):
    writers = shipped.training_writers
    assert len(writers) > 75 and not any(is_held_out(w) for w in writers)
    assert DEFAULT_READER.stat().st_size < 5e6


def test_shipped_combination_does_not_lose_to_its_best_member(shipped):
    # the build's own validation figures (writer-disjoint folds): the rule it enforces, recorded
    m = shipped.meta_
    combined = float(m["val_accuracy_combined"])
    assert combined >= float(m["val_accuracy_reader"]) and combined >= float(m["val_accuracy_template"])
    assert combined >= float(m["val_accuracy_cnn"]) and shipped.picture_net_ is not None  # the third member
    assert 0.0 <= float(m["tess_gate"]) <= 1.0 and float(m["temperature"]) > 0


def test_reader_reads_the_fixture_writers_pen_paths(fixture_digits, shipped):
    # upright pen paths of five held-out writers (not taught through the arm: the reader's other source);
    # measured 45 of 50 (two of the writers, syn/tds-dig21 and ced/KKFG6658, are the development file's hardest:
    # 5s begun at the bar's right end, 2s with a loop); the floor allows two more misses
    X = np.array([reader_features(d.strokes_mm()) for d in fixture_digits])
    y = np.array([int(d.label) for d in fixture_digits])
    right = int((shipped.predict(X) == y).sum())
    assert right >= 43, right


def test_recogniser_names_every_writer_it_was_fitted_on(shipped):
    rec = Recogniser(use_tesseract=False)
    assert shipped.training_writers <= rec.training_writers
    assert rec.template_.template_writers <= rec.training_writers


def _as_knowledge_model(strokes):
    # upright ink as a knowledge model: the strokes in order, one pen-up sample between two of them
    Y, pen = [], []
    for k, s in enumerate(strokes):
        s = np.asarray(s, float)
        if k:
            Y.append((Y[-1][-1:] + s[:1]) / 2)
            pen.append([False])
        Y.append(s)
        pen.append([True] * len(s))
    return np.concatenate(Y), np.concatenate(pen)


def test_recogniser_is_a_scikit_learn_classifier_of_knowledge_models(fixture_digits):
    from sklearn.base import is_classifier

    X = [_as_knowledge_model(d.strokes_mm()) for d in fixture_digits]
    y = np.array([int(d.label) for d in fixture_digits])
    rec = Recogniser(use_tesseract=False)
    assert is_classifier(rec) and not rec.__sklearn_tags__().input_tags.two_d_array
    twin = clone(rec)
    assert twin.get_params() == rec.get_params() and twin is not rec
    assert rec.predict(X[:3]).shape == (3,) and rec.predict_proba(X[:3]).shape == (3, 10)
    # refitting the combination on these writers: the grid holds each member alone, so on the models it was
    # fitted on it is never less accurate than either member
    rec.fit(X, y)
    rep = rec.fit_report_
    assert rep["accuracy"] >= max(rep["accuracy_reader"], rep["accuracy_template"], rep["accuracy_cnn"] or 0.0)
    assert rec.reader_weight_ + rec.template_weight_ + rec.cnn_weight_ == pytest.approx(1.0) and rec.temperature_ > 0
    assert (rec.predict(X) == y).mean() == pytest.approx(rep["accuracy"])
    rec.set_params(threshold=0.99)  # a parameter changed: the fitted state is read again with it
    assert rec.threshold_ == 0.99
    with pytest.raises(ValueError, match="as many knowledge models as digits"):
        Recogniser(use_tesseract=False).fit(X[:3], y[:2])


def test_sample_weights_weigh_digits_and_bad_ones_are_refused(fixture_digits):
    X = np.array([reader_features(d.strokes_mm()) for d in fixture_digits])
    y = np.array([int(d.label) for d in fixture_digits])
    writers = np.array([d.writer for d in fixture_digits])
    # one writer's digits given wrong labels at weight 0 teach nothing: the others' are still learned
    bad = writers == writers[0]
    y_noisy = np.where(bad, (y + 3) % 10, y)
    w = np.where(bad, 0.0, 1.0)
    rd = DigitReader(hidden=16, views=("all",), max_iter=200).fit(X, y_noisy, sample_weight=w)
    assert (rd.predict(X[~bad]) == y[~bad]).mean() > 0.9
    # weights all alike are no weights
    a = DigitReader(hidden=8, views=("all",), max_iter=5).fit(X, y, sample_weight=np.full(len(y), 3.0))
    b = DigitReader(hidden=8, views=("all",), max_iter=5).fit(X, y)
    np.testing.assert_allclose(a.predict_proba(X), b.predict_proba(X), atol=1e-5)
    for sw in (np.ones(3), np.full(len(y), np.nan), -np.ones(len(y)), np.zeros(len(y))):
        with pytest.raises(ValueError, match="sample weights"):
            DigitReader(hidden=8, max_iter=5).fit(X, y, sample_weight=sw)


def test_the_labelling_draw_by_writer_spreads_writers_and_keeps_labels_even(fixture_digits):
    from collections import Counter

    from isac_handwriting.strokes import stratified

    # one prolific writer (every fixture digit of the first writer, five times) among the five
    first = fixture_digits[0].writer
    many = fixture_digits + [d for d in fixture_digits if d.writer == first] * 4
    for by_writer in (False, True):
        s = stratified(many, 30, seed=1, by_writer=by_writer)
        assert len(s) == 30 and set(Counter(d.label for d in s).values()) == {3}
    by_label = Counter(d.writer for d in stratified(many, 30, seed=1))
    spread = Counter(d.writer for d in stratified(many, 30, seed=1, by_writer=True))
    assert by_label[first] > 12 and max(spread.values()) - min(spread.values()) <= 1  # 6 of each of the five
    assert stratified(many, 30, seed=1) == stratified(many, 30, seed=1)  # seeded


def test_picture_network_learns_and_is_stored_with_the_reader(fixture_digits, tmp_path):
    # the combination's third member: a small convolutional network on the ink's picture, trained with PyTorch (the
    # handwriting library's build extra) and read from its ONNX file by cv2.dnn
    pytest.importorskip("torch", reason="PictureNet.fit needs the build extra: pip install -e 'skills/handwriting[build]'")
    from isac_handwriting.reading import PictureNet, ink_picture

    X = np.array([ink_picture(d.strokes_mm()) for d in fixture_digits])
    y = np.array([int(d.label) for d in fixture_digits])
    assert X.shape == (len(y), 28, 28) and X.max() > 0.5
    with pytest.raises(NotFittedError, match="not fitted"):
        PictureNet().predict(X)
    with pytest.raises(ValueError, match=r"shape \(n, 28, 28\)"):
        PictureNet(max_iter=1).fit(X[:, :20], y)
    with pytest.raises(ValueError, match="hidden"):
        PictureNet(hidden=0).fit(X, y)
    net = PictureNet(hidden=32, max_iter=60, batch_size=25)
    assert clone(net).get_params() == net.get_params() and not net.__sklearn_tags__().input_tags.two_d_array
    net.fit(X, y)
    np.testing.assert_allclose(net.predict_proba(X).sum(1), 1.0, atol=1e-5)
    assert (net.predict(X) == y).mean() > 0.9  # it can at least learn what it was shown
    Xr = np.array([reader_features(d.strokes_mm()) for d in fixture_digits])
    rd = DigitReader(hidden=16, views=("all",), max_iter=50).fit(Xr, y)
    back = DigitReader.load(rd.save(tmp_path / "reader.npz", picture_net=net, cnn_weight=np.float64(0.4)))
    assert back.picture_net_ is not None and back.picture_net_.get_params() == net.get_params()
    np.testing.assert_allclose(back.picture_net_.predict_proba(X), net.predict_proba(X), atol=2e-2)  # float16
    rec = Recogniser(use_tesseract=False, reader=back)
    r = rec.recognise(*_as_knowledge_model(fixture_digits[0].strokes))
    assert rec.cnn_weight_ == pytest.approx(0.4) and r.cnn_label in [str(c) for c in range(10)]
    assert DigitReader.load(rd.save(tmp_path / "plain.npz")).picture_net_ is None  # a file without one: two members
