import pytest
"""MotionModel and KnowledgeModel pipelines: reconstruction, speed, bit-identical round trips."""

import itertools
import json
import statistics
import time
from functools import lru_cache

import numpy as np

from isac_skill_writing.models import KnowledgeModel, MotionModel
from isac_skill_writing.models._demo_data import iter_digits, sim_demonstration
from isac_skill_writing.models._demo_data import DATA_PATH
from isac_sim.digits import DEFAULT_SUBSET

# these statistics are over hundreds of held-out digits: on a clone without the shared UNIPEN file
# (../shared/data, or $ISAC_UNIPEN) the shipped 100-digit subset is too small, and they are skipped, saying so
pytestmark = pytest.mark.skipif(DATA_PATH == DEFAULT_SUBSET, reason="needs the shared UNIPEN file (../shared/data "
                                "or $ISAC_UNIPEN)")


@lru_cache(maxsize=1)
def demos(n: int = 20):
    digs = list(itertools.islice(iter_digits(held_out=True), 0, 3000, 29))[:n]
    return [(d["label"], *sim_demonstration(d)) for d in digs]


def test_motion_model_reconstructs_the_demonstration():
    rms = []
    for label, t, theta, pen, xy in demos():
        mm = MotionModel.learn(t, theta)
        rec = mm.reconstruct(t)
        assert rec.shape == theta.shape
        rms.append(np.sqrt(np.mean((rec - theta) ** 2)))
        _, Yd = mm.dmp.generate()
        assert np.abs(Yd - rec).max() < 0.05
    assert np.median(rms) < 0.005 and max(rms) < 0.01, rms


def test_learning_is_fast_enough():
    ts = []
    for label, t, theta, pen, xy in demos():
        c = time.perf_counter()
        MotionModel.learn(t, theta)
        KnowledgeModel.learn(theta, pen_down=pen)
        ts.append(time.perf_counter() - c)
    # goal 0.1 s median on one free core; the bound leaves room for a shared CI machine
    assert statistics.median(ts) < 0.3, ts


def test_round_trips_are_bit_identical():
    label, t, theta, pen, xy = demos()[0]
    mm = MotionModel.learn(t, theta)
    p, a = mm.to_state()
    back = MotionModel.from_state(json.loads(json.dumps(p)), {k: v.copy() for k, v in a.items()})
    tq = np.linspace(t[0], t[-1], 250)
    assert np.array_equal(back.reconstruct(tq), mm.reconstruct(tq))
    assert np.array_equal(back.dmp.generate()[1], mm.dmp.generate()[1])
    km = KnowledgeModel.learn(theta, pen_down=pen)
    kp, ka = km.to_state()
    kb = KnowledgeModel.from_state(json.loads(json.dumps(kp)), ka)
    assert np.array_equal(kb.embedding_, km.embedding_) and np.array_equal(kb.embedding01_, km.embedding01_)
    assert km.embedding_.shape == (pen.sum(), 2)
    assert np.all((km.embedding01_ >= 0) & (km.embedding01_ <= 1))
