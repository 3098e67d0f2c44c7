"""The central executive gives a skill a view of long-term memory before it learns (issue 28): in a real group,
ana teaches a 3, says it is her 8 (``isac memory relabel``), and teaches the same 3 again: the writing skill read
the second with ana's relabelled model (the nearest, labelled 8), through the executive's LTM calls, and did
not label it 3 against her; bo's 3 is read with bo's memory, which holds none of ana's models."""

from __future__ import annotations

import json

import pytest

from isac_arch.memory.ltm import LtmStore

pytestmark = pytest.mark.slow

AGENTS = ["ltm", "stm", "wms", "actuator", "routine", "encoder", "executive"]


def _teach(g, item: str, person: str) -> dict:
    return json.loads(g.cli("teach", item, "--by", person, "--json").stdout)


def test_the_executive_gives_the_skill_the_persons_models_and_a_relabel_counts_at_once(group_factory):
    with group_factory(agents=AGENTS, overrides={"agents.actuator.params.pacing": "fast"}) as g:
        first = _teach(g, "3", "ana")
        assert first["result"] in ("model_learned", "label_needed")
        g.cli("memory", "relabel", first["model"], "8")
        again = _teach(g, "3", "ana")
        bo = _teach(g, "3", "bo")

    with LtmStore(g.cfg.paths.ltm, readonly=True) as store:
        second = store.get(again["model"], arrays=False)
        mem = second.meta["recognised"]["memory"]
        assert mem["models"] == 1 and mem["nearest"][0]["model"] == first["model"]
        assert mem["nearest"][0]["label"] == "8"  # the relabel, read at the next learning: nothing rebuilt
        assert second.label != "3"  # the readers' 3 against ana's own model of that shape: not guessed
        theirs = store.get(bo["model"], arrays=False).meta["recognised"]["memory"]
        assert theirs["models"] == 0  # bo's memory holds none of ana's models
