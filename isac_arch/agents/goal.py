"""The goal agent: turns a heard command into goals, by the lexicon (eq. 27: Action + Object).

It knows words, not behaviours: a command it can parse becomes a ``goal`` event for the central executive,
which checks long-term memory for the behaviour models. A command it cannot parse gets its answer at once
(a ``response`` event with ``ok: false`` and an error event), and nothing moves.

A spoken command (:class:`~isac_arch.messages.SpokenCommand`) may have been misheard, and the robot never
acts on a word it did not hear: when the recogniser's confidence is below ``confirm_below``, or its runner-up
would make the robot do something else, the goal agent asks (``event/confirm``: "Did you say: write the number
6?") and waits ``confirm_timeout_s`` for a yes or a no, by voice or by text (``isac say yes``). Yes: the goal
goes to the executive on the command's own request. No: it asks about the runner-up, if there is one, else
nothing is done. No answer in time, or another command: nothing is done, and the command is answered so.

The question names what a yes would make the robot do (:func:`said_as`: the parsed goals, not the words
heard), so a yes to a garbled hypothesis cannot start another skill's action unsaid: a command heard as another
skill's is asked as that skill's, its object named by the skill's cue word ("Did you say: draw the <cue> a?").
"""

from __future__ import annotations

import time
from typing import Any

from ..agent import Agent
from ..blackboard import Incoming
from ..language import CommandError, parse_command
from ..messages import NoArgs, ParseArgs, SpokenCommand, TextCommand
from ..skills import discover_skills, merged_lexicon
from ..speech.grammar import answer_of

__all__ = ["GoalAgent", "said_as"]

_ARTICLES = ("the", "a", "an")
#: a speed factor as the parser reads it from words (isac_arch.language), said back
_SPEED_WORDS = {2.0: "twice as fast", 1.5: "quickly", 0.5: "slowly", 1.0: "at normal speed"}


def _cues(lexicon: dict[str, list[dict[str, Any]]], skill: str) -> list[str]:
    """The skill's own words that say what kind of object follows (a skill's cue, e.g. "number", "word"), in the
    lexicon's order."""
    return [w for w, ms in lexicon.items() if w not in _ARTICLES
            and any(m.get("category") == "filler" and m.get("skill") == skill for m in ms)]


def _modifiers_said(mods: dict[str, Any]) -> str:
    out = []
    for k, v in mods.items():
        if k == "size_mm":
            out.append(f"{float(v):g} mm tall")
        elif k == "speed":
            out.append(_SPEED_WORDS.get(float(v), f"at {float(v):g} times the speed"))
        else:  # a skill's modifier ("case=lower"): its value and key
            out.append(f"{v} {k}")
    return ", ".join(out)


def _object_said(g: dict[str, Any]) -> str:
    """A goal's object as the question says it: a number in numerals ("105" for "one hundred and five"), anything
    else as it was said ("there", not its entry "pose")."""
    obj = str(g["object"])
    words = (g.get("words") or "").split()[1:]
    return obj if obj.isdigit() or not words else " ".join(words)


def said_as(goals: list[dict[str, Any]], lexicon: dict[str, list[dict[str, Any]]], command: str = "") -> str:
    """What ``goals`` would make the robot do, in words, as the question says it: the verb as said, and where the
    verb is more than one skill's ("write": two skills'), the kind of object by the skill's own
    cue word (the one the command said, else its first): "write the number 6",
    "write the numbers 4 and 2, 30 mm tall", "do circle"."""
    said = command.lower().split()
    parts: list[str] = []
    i = 0
    while i < len(goals):
        g = goals[i]
        j = i + 1
        while j < len(goals) and all(goals[j][k] == g[k] for k in ("skill", "action", "modifiers")) \
                and (goals[j].get("words") or "").split()[:1] == (g.get("words") or "").split()[:1]:
            j += 1
        verb = ((g.get("words") or "").split() or [g["action"]])[0]
        owners = {m.get("skill") for m in lexicon.get(verb, []) if m.get("category") == "action"}
        objects = " and ".join(_object_said(x) for x in goals[i:j])
        cues = _cues(lexicon, g["skill"]) if len(owners) > 1 else []
        if cues:
            cue = next((w for w in said if w in cues), cues[0])
            one, many = cue.removesuffix("s"), cue if cue.endswith("s") else cue + "s"
            cue = many if j - i > 1 and many in cues else one if j - i == 1 and one in cues else cue
            parts.append(f"{verb} the {cue} {objects}")
        else:
            parts.append(f"{verb} {objects}")
        mods = _modifiers_said(g["modifiers"])
        if mods:
            parts[-1] += f", {mods}"
        i = j
    return " and ".join(parts)


class GoalAgent(Agent):
    role = "goal agent: parses commands into goals; asks before acting on one it may have misheard"
    reads = ("percept.text",)
    writes = ("event", "error", "speech.query")
    events = ("goal", "confirm", "response")
    serves = ("goal.query",)
    op_args = {"parse": ParseArgs, "lexicon": NoArgs, "ping": NoArgs}
    default_rate_hz = 4.0  # only to time a question out

    def setup(self) -> None:
        self.skills = discover_skills()
        self.lexicon = merged_lexicon(self.cfg.lexicon, self.skills)
        self.confirm_below = float(self.params.get("confirm_below", 0.975))
        self.confirm_timeout_s = float(self.params.get("confirm_timeout_s", 20.0))
        self.max_questions = int(self.params.get("max_questions", 3))
        #: the question waiting for its answer: command, goals, request, runners-up not asked yet, deadline
        self.pending: dict[str, Any] | None = None

    def parse(self, text: str) -> list[dict[str, Any]]:
        return [g.to_dict() for g in parse_command(text, self.lexicon)]

    def _same(self, a: list[dict[str, Any]], b: list[dict[str, Any]]) -> bool:
        key = [(g["skill"], g["action"], g["object"], sorted(g["modifiers"].items())) for g in a]
        return key == [(g["skill"], g["action"], g["object"], sorted(g["modifiers"].items())) for g in b]

    def on_message(self, msg: Incoming) -> None:
        p = msg.payload
        if not isinstance(p, TextCommand):
            return
        spoken = isinstance(p, SpokenCommand)
        answer = answer_of(p.text)
        if answer is not None:
            self._on_answer(p, answer, spoken)
            return
        try:
            goals = self.parse(p.text)
        except CommandError as exc:
            self.bb.error(exc.code, str(exc), key=msg.key, request_id=p.request_id)
            self.publish_event("response", {"ok": False, "text": str(exc), "command": p.text,
                                            "word": exc.word}, request_id=p.request_id)
            return
        if self.pending is not None:
            self._give_up("a new command came before the answer: nothing was done")
        if spoken:
            assert isinstance(p, SpokenCommand)
            others = []
            for alt in p.alternatives:
                try:
                    g = self.parse(alt.text)
                except CommandError:
                    continue
                if not self._same(g, goals) and all(not self._same(g, o[1]) for o in others):
                    others.append((alt.text, g))
            reason = ""
            if p.confidence < self.confirm_below:
                reason = f"confidence {p.confidence:.2f} is below {self.confirm_below:g}"
            elif others:
                reason = f"it may have been '{others[0][0]}', which would do something else"
            if reason:
                self._ask(p.text, goals, p.request_id, p.direction, others, p.confidence, reason, first=True,
                          utterance=p.utterance, asked=[p.text])
                return
        self._goal(p.text, goals, p.direction, p.request_id)

    def _goal(self, text: str, goals: list[dict[str, Any]], direction: Any, rid: str | None) -> None:
        self.publish_event("goal", {"command": text, "goals": goals, "direction": direction}, request_id=rid)

    # -- the confirmation dialogue --------------------------------------------------------------------
    def _ask(self, text: str, goals: list[dict[str, Any]], rid: str | None, direction: Any,
             others: list[tuple[str, list[dict[str, Any]]]], confidence: float | None, reason: str,
             first: bool, utterance: str | None = None, asked: list[str] | None = None) -> None:
        # what a yes would do, not only the words heard: a garbled hypothesis is asked as the action it means
        question = f"{'Did' if first else 'Then did'} you say: {said_as(goals, self.lexicon, text)}?"
        self.pending = {"command": text, "goals": goals, "request_id": rid, "direction": direction,
                        "others": others, "deadline": time.monotonic() + self.confirm_timeout_s,
                        "utterance": utterance, "asked": list(asked or [text]), "question": question}
        self.log.info("asking %r (%s)", question, reason)
        self.publish_event("confirm", {"question": question, "command": text, "goals": goals,
                                       "confidence": confidence, "timeout_s": self.confirm_timeout_s,
                                       "reason": reason}, request_id=rid)

    def _on_answer(self, p: TextCommand, yes: bool, spoken: bool) -> None:
        word = "yes" if yes else "no"
        if self.pending is None:
            self.publish_event("response", {"ok": False, "text": f"'{word}' to what? I asked nothing",
                                            "command": p.text}, request_id=p.request_id)
            return
        if spoken and isinstance(p, SpokenCommand) and p.confidence < self.confirm_below:
            # an answer misheard is no answer: the question stands
            self.publish_event("response", {"ok": False, "command": p.text, "text": f"I am not sure you said "
                                            f"'{word}' (confidence {p.confidence:.2f}): say yes or no again, or "
                                            "type it (isac say yes)"}, request_id=p.request_id)
            return
        q = self.pending
        if q.get("waiting_more"):
            self.publish_event("response", {"ok": False, "command": p.text, "text": "a moment: I am listening to "
                                            "it again"}, request_id=p.request_id)
            return
        self.pending = None
        if yes:
            self._goal(q["command"], q["goals"], q["direction"], q["request_id"])
            self.publish_event("response", {"ok": True, "text": f"confirmed: {q['command']}", "command": p.text},
                               request_id=p.request_id)
            return
        if len(q["asked"]) >= self.max_questions:
            q["others"] = []
        if q["others"]:
            self._ask_next(q, q["others"], p)
            return
        if q["utterance"] and len(q["asked"]) < self.max_questions:
            # more listeners may have heard something else: the speech agent asks them (only now, after a no)
            self.publish_event("response", {"ok": True, "text": f"not {q['command']}: listening to it again",
                                            "command": p.text}, request_id=p.request_id)
            self.spawn(self._more(q))
            return
        self._not_done(q, p.request_id, p.text)

    def _ask_next(self, q: dict[str, Any], others: list[tuple[str, list[dict[str, Any]]]],
                  answer: TextCommand | None = None) -> None:
        text, goals = others[0]
        self._ask(text, goals, q["request_id"], q["direction"], others[1:], None,
                  f"you said no to '{q['command']}'", first=False, utterance=q["utterance"],
                  asked=[*q["asked"], text])
        if answer is not None:
            self.publish_event("response", {"ok": True, "text": f"not {q['command']}: asked about {text}",
                                            "command": answer.text}, request_id=answer.request_id)

    def _not_done(self, q: dict[str, Any], answer_rid: str | None, answer_text: str | None) -> None:
        self.publish_event("response", {"ok": False, "command": q["command"],
                                        "text": f"not done: you said '{q['command']}' was not what you said; "
                                                "say the command again"}, request_id=q["request_id"])
        if answer_text is not None:
            self.publish_event("response", {"ok": True, "text": f"understood: '{q['command']}' is not done",
                                            "command": answer_text}, request_id=answer_rid)

    def _more(self, q: dict[str, Any]) -> Any:
        self.pending = {**q, "others": [], "waiting_more": True}
        mine = self.pending
        others: list[tuple[str, list[dict[str, Any]]]] = []
        try:
            r = yield self.call("speech.query", "alternatives", {"utterance": q["utterance"], "known": q["asked"]},
                                timeout=10.0)
            texts = list(r.data.get("texts", [])) if r.ok and isinstance(r.data, dict) else []
        except Exception as exc:  # no speech agent, or it did not answer: nothing more to ask
            self.log.info("no more hypotheses of %s: %s", q["utterance"], exc)
            texts = []
        if self.pending is not mine:  # the question was given up meanwhile (timeout, a new command)
            return
        self.pending = None
        for t in texts:
            try:
                g = self.parse(t)
            except CommandError:
                continue
            others.append((t, g))
        if others:
            self._ask_next(q, others)
        else:
            self._not_done(q, None, None)

    def _give_up(self, why: str) -> None:
        q = self.pending
        self.pending = None
        if q is not None:
            self.publish_event("response", {"ok": False, "command": q["command"], "text": why},
                               request_id=q["request_id"])

    def tick(self, now: float) -> None:
        # while the speech agent listens again, its own call's timeout bounds the wait
        if self.pending is not None and not self.pending.get("waiting_more") and now >= self.pending["deadline"]:
            self._give_up(f"no yes or no within {self.confirm_timeout_s:g} s to "
                          f"'{self.pending['question']}': nothing was done")

    # -- queries --------------------------------------------------------------------------------------
    def op_parse(self, args: dict[str, Any], arrays: dict[str, Any]) -> dict[str, Any]:
        try:
            return {"ok": True, "goals": self.parse(str(args.get("text", "")))}
        except CommandError as exc:
            return {"ok": False, "error": str(exc), "word": exc.word, "code": exc.code}

    def op_lexicon(self, args: dict[str, Any], arrays: dict[str, Any]) -> dict[str, Any]:
        return {"words": self.lexicon, "skills": sorted(self.skills)}
