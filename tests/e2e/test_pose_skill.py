"""The minimal second skill (tests/skill_echo, "pose") learns and acts through the same interface as writing."""

import numpy as np
import pytest

from isac_arch.messages import Event, TextCommand

pytestmark = pytest.mark.slow


def test_pose_is_learned_from_an_episode_and_reached_on_command(group_factory):
    agents = ["ltm", "wms", "actuator", "routine", "goal", "executive", "rehearsal"]
    with group_factory(agents=agents, overrides={"agents.actuator.params.pacing": "fast"}) as g:
        q0 = np.array(g.request("actuator.query", "state").data["q"])
        q1 = q0 + np.array([0.2, -0.1, 0.1, 0.0, 0.1, 0.0])
        t = np.linspace(0.0, 1.0, 50)
        theta = np.c_[q0 + (q1 - q0) * t[:, None], t]  # (50, 7): six angles and time
        ep = g.request("ltm.query", "put", {"memory": "episodic", "kind": "pose_demonstration",
                                            "status": "unlabelled"}, arrays={"theta": theta}).data["id"]
        learned = g.listen("event/model_learned")
        # announced as the encoder announces a demonstration: the executive picks the skill by episode kind
        g.inject("event/episode_stored", Event(name="episode_stored", data={"id": ep, "kind": "pose_demonstration"}))
        m = g.wait_for(lambda m: m.payload.data.get("episode") == ep, 20, inbox=learned)
        assert m.payload.data["skill"] == "pose" and m.payload.data["label"] == "pose"
        model = g.request("ltm.query", "get", {"id": m.payload.data["model"]})
        assert model.data["label"] == "pose" and model.data["skill"] == "pose"
        g.listen("event/response")
        g.inject("percept/text", TextCommand(text="reach pose", request_id="r1"))
        resp = g.wait_event("response", timeout=60, predicate=lambda m: m.payload.request_id == "r1")
        assert resp.payload.data["ok"], resp.payload.data["text"]
        q_end = np.array(g.request("actuator.query", "state").data["q"])
        assert np.abs(q_end - q1).max() < 0.01  # reached within 0.01 rad
