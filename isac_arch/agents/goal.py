"""The goal agent: turns a heard command into goals, by the lexicon (eq. 27: Action + Object)."""

from __future__ import annotations

from ..agent import Agent
from ..blackboard import Incoming
from ..messages import TextCommand

__all__ = ["GoalAgent"]


class GoalAgent(Agent):
    role = "goal agent: parses commands into goals"
    reads = ("percept.text",)
    writes = ("event", "error")
    serves = ("goal.query",)

    def on_message(self, msg: Incoming) -> None:
        p = msg.payload
        if not isinstance(p, TextCommand):
            return
        self.publish_event("response", {"text": f"heard {p.text!r}", "ok": True}, request_id=p.request_id)
