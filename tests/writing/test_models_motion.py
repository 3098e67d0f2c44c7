"""MotionModel and KnowledgeModel pipelines: reconstruction and bit-identical round trips (their speed is
``isac bench learning``'s)."""

import json
from functools import lru_cache

import numpy as np

from isac_handwriting.models import KnowledgeModel, MotionModel
from isac_handwriting.models._demo_data import sim_demonstration

from digit_data import held_out_records  # the shipped fixture, or the large shared sample when present


@lru_cache(maxsize=1)
def demos(n: int = 20):
    digs = held_out_records(n, step=29)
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
