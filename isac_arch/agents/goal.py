"""The goal agent: turns a heard command into goals, by the lexicon (eq. 27: Action + Object).

It knows words, not behaviours: a command it can parse becomes a ``goal`` event for the central executive,
which checks long-term memory for the behaviour models. A command it cannot parse gets its answer at once
(a ``response`` event with ``ok: false`` and an error event), and nothing moves.
"""

from __future__ import annotations

from typing import Any

from ..agent import Agent
from ..blackboard import Incoming
from ..language import CommandError, parse_command
from ..messages import NoArgs, ParseArgs, TextCommand
from ..skills import discover_skills, merged_lexicon

__all__ = ["GoalAgent"]


class GoalAgent(Agent):
    role = "goal agent: parses commands into goals"
    reads = ("percept.text",)
    writes = ("event", "error")
    serves = ("goal.query",)
    op_args = {"parse": ParseArgs, "lexicon": NoArgs, "ping": NoArgs}

    def setup(self) -> None:
        self.skills = discover_skills()
        self.lexicon = merged_lexicon(self.cfg.lexicon, self.skills)

    def parse(self, text: str) -> list[dict[str, Any]]:
        return [g.to_dict() for g in parse_command(text, self.lexicon)]

    def on_message(self, msg: Incoming) -> None:
        p = msg.payload
        if not isinstance(p, TextCommand):
            return
        try:
            goals = self.parse(p.text)
        except CommandError as exc:
            self.bb.error(exc.code, str(exc), key=msg.key, request_id=p.request_id)
            self.publish_event("response", {"ok": False, "text": str(exc), "command": p.text,
                                            "word": exc.word}, request_id=p.request_id)
            return
        self.publish_event("goal", {"command": p.text, "goals": goals, "direction": p.direction},
                           request_id=p.request_id)

    def op_parse(self, args: dict[str, Any], arrays: dict[str, Any]) -> dict[str, Any]:
        try:
            return {"ok": True, "goals": self.parse(str(args.get("text", "")))}
        except CommandError as exc:
            return {"ok": False, "error": str(exc), "word": exc.word, "code": exc.code}

    def op_lexicon(self, args: dict[str, Any], arrays: dict[str, Any]) -> dict[str, Any]:
        return {"words": self.lexicon, "skills": sorted(self.skills)}
