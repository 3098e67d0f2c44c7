"""The central executive: the deliberative loop (learning, planning) and the hand-over to the routine loop.

Learning stage (the article, Figures 6–7): ``episode_stored`` → fetch the episode from episodic LTM → every skill
that learns from that kind of episode learns a behaviour model → the model goes to procedural LTM (labelled
or not), its label to semantic LTM → ``model_learned`` (or ``label_needed``, when no skill was confident).

Generation stage (Figures 8–9): ``goal`` (from the goal agent) → retrieve the labelled models from LTM (a
missing one is answered at once and nothing moves) → the skill plans → internal rehearsal in a private
simulation, judged by the skill → the plan goes to working memory and the routine loop executes it →
``execution_done`` → the skill's outcome, stored in episodic LTM → the next goal, or the ``response``.

A command is an explicit state machine (:data:`STATES`: ``retrieving → planning → rehearsing →
handing_over → executing → assessing → storing``, then the answer), run as one task of the agent framework:
every request to another agent is sent without waiting, so the executive keeps answering (``state``,
``stop``) while a command is under way. Every state has a deadline: a request unanswered within its
timeout, or an execution that never ends, answers the command ``ok: false`` with the reason, and the next
command is taken.
"""

from __future__ import annotations

import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, Iterator

import numpy as np

from ..agent import Agent, Future
from ..blackboard import Incoming, QueryFailed
from ..memory.client import LtmCalls, LtmError
from ..messages import Event, ExecutiveState, LatentTrack, LearnArgs, NoArgs, PlanLatent, PlanPath, Reply, json_safe
from ..skills import (
    MEMORY_HOOK, Episode, Execution, Goal, MemoryModel, ObserverAction, Outcome, Plan, Rehearsal, Skill, SkillError,
    StoredModel, discover_skills)

__all__ = ["CentralExecutiveAgent", "STATES", "plan_arrays"]

#: figures a skill returns are stored with the model as uint8 arrays named ``png_<name>``
PNG_PREFIX = "png_"

#: a memory view's models whose arrays are not yet at hand are fetched this many requests at a time
MEMORY_FETCH_BATCH = 16

#: the most points of a plan's tool path said on ``plan/path`` (for a viewer: a longer plan is decimated)
PLAN_PATH_POINTS = 600
#: the most points of each latent trajectory said on ``plan/latent``
PLAN_LATENT_POINTS = 200

#: the states of a command, in order (``idle`` between commands)
STATES = ("idle", "retrieving", "planning", "rehearsing", "handing_over", "executing", "assessing", "storing")


def plan_arrays(plan: Plan) -> dict[str, np.ndarray]:
    out = {"t": np.asarray(plan.t, float), "q": np.asarray(plan.q, float), "tip": np.asarray(plan.tip, float),
           "tool_contact": np.asarray(plan.tool_contact, bool)}
    if plan.force is not None:
        out["force"] = np.asarray(plan.force, float)
    return out


@dataclass
class Task:
    request_id: str | None
    command: str
    goals: list[dict[str, Any]]
    index: int = 0
    state: str = "retrieving"
    started: float = field(default_factory=time.time)
    results: list[dict[str, Any]] = field(default_factory=list)
    #: (skill, label) -> the model id found when the command was checked: looked up once a command
    model_ids: dict[tuple[str, str], str] = field(default_factory=dict)


class _PeerLost(RuntimeError):
    """An agent the execution depends on exited while it ran."""


class _Failed(Exception):
    """A command cannot go on: ``code`` for the error event, the message for the person who asked."""

    def __init__(self, code: str, text: str):
        super().__init__(text)
        self.code = code


class CentralExecutiveAgent(Agent):
    role = "central executive: learning and planning, with LTM and internal rehearsal"
    reads = ("event",)
    writes = ("event", "error", "executive.state", "plan.path", "plan.latent", "ltm.query", "wms.query",
              "actuator.query", "rehearsal.query", "routine.query")
    events = ("label_needed", "model_learned", "response")
    serves = ("executive.query", "skills.query")
    shared_imports = ("numpy", "scipy.interpolate", "pinocchio")  # the skills' learning and planning
    op_args = {"state": NoArgs, "skills": NoArgs, "learn": LearnArgs, "ping": NoArgs}

    def setup(self) -> None:
        # the skills (and what they import: scikit-learn, the handwriting library, OpenCV) are loaded at the
        # first learning, command or `skills` query (:attr:`skills`), not here: a waiting executive carries none
        self.ltm = LtmCalls(timeout=float(self.params.get("ltm_timeout_s", 20.0)))
        #: how long past its planned duration an execution may run before it is given up
        self.execution_slack_s = float(self.params.get("execution_slack_s", 30.0))
        self.tasks: deque[Task] = deque()
        self.current: Task | None = None
        self.learned = 0
        self._exec: tuple[str, Future] | None = None  # the execution under way: its id, and what ends it
        #: per skill, the (id, created) of the models whose arrays a memory view gave it and it learned with
        self._memory_given: dict[str, set[tuple[str, float]]] = {}
        # commands an executive before this one took and never answered (it was killed): answered now
        self.spawn(self._answer_orphans())

    @cached_property
    def skill_classes(self) -> dict[str, type[Skill]]:
        """Every installed skill class, discovered at the first use (a broken one is logged then)."""
        return discover_skills()

    @cached_property
    def skills(self) -> dict[str, Skill]:
        """The skills, made for the group's body at the first learning or command."""
        from ..body import load_body  # the declaration only: the body's MJCF is read by whichever skill needs it

        body = load_body(self.cfg.body)
        return {n: c(self.cfg.skills.get(n, {}), body=body) for n, c in self.skill_classes.items()}

    # -- events ------------------------------------------------------------------------------------------
    def on_message(self, msg: Incoming) -> None:
        p = msg.payload
        if not isinstance(p, Event):
            return
        if p.name == "episode_stored":
            self.spawn(self._learn(str(p.data["id"]), request_id=p.request_id))
        elif p.name == "goal":
            task = Task(p.request_id, p.data.get("command", ""), list(p.data.get("goals", [])))
            self.log_work(task.request_id, "command %r taken: %d goal(s), %d before it", task.command,
                          len(task.goals), len(self.tasks) + (self.current is not None))
            self.tasks.append(task)
            self.spawn(self._remember(task))
            self._next_task()
        elif p.name == "execution_done" and self._exec is not None and p.request_id == self._exec[0]:
            self._exec[1].set(dict(p.data))
        elif p.name == "label_changed" and p.data.get("kind") == "behaviour_model" and p.data.get("label"):
            self.spawn(self._label_changed(p.data))

    def on_agent_exited(self, name: str, data: dict[str, Any]) -> None:
        # the execution under way needs the routine loop and the arm for its whole length: without them it
        # is over (the restarted ones know nothing of it), and the command is answered now
        if self._exec is not None and name in ("routine", "actuator"):
            # another host's agent lost with its link comes with the supervisor's reason (issue 29)
            why = data.get("reason") or f"the {name} agent exited during the execution"
            self._exec[1].fail(_PeerLost(str(why)))

    # -- commands survive this agent's own restart: each taken command is noted in working memory ------------
    def _remember(self, task: Task) -> Iterator[Any]:
        if task.request_id:
            try:
                yield self.call("wms.query", "put", {"key": f"task:{task.request_id}", "kind": "command",
                                                     "priority": 0.5, "value": {"command": task.command,
                                                                                "request_id": task.request_id}},
                                timeout=5.0)
            except QueryFailed:
                pass  # without working memory a restart cannot answer it; the command itself goes on

    def _forget(self, task: Task) -> Iterator[Any]:
        if task.request_id:
            try:
                yield self.call("wms.query", "remove", {"key": f"task:{task.request_id}"}, timeout=5.0)
            except QueryFailed:
                pass

    def _answer_orphans(self) -> Iterator[Any]:
        try:
            r = yield self.call("wms.query", "items", {"kind": "command", "values": True}, timeout=10.0)
        except QueryFailed:
            return
        chunks = r.data.get("chunks", []) if r.ok else []
        if not chunks:
            return
        try:  # whatever the routine loop still runs was handed over by the executive that died
            yield self.call("routine.query", "abort", timeout=5.0)
        except QueryFailed:
            pass
        for c in chunks:
            v = c.get("value") or {}
            orphan = Task(v.get("request_id"), str(v.get("command", "")), [])
            self.bb.error("executive_restarted", f"'{orphan.command}' was not finished: the central executive "
                          "restarted during it", request_id=orphan.request_id)
            self._respond(orphan, False, f"I could not finish '{orphan.command}': my central executive "
                          "restarted during it; nothing more will be done, say it again")
            yield from self._forget(orphan)

    # -- learning stage ------------------------------------------------------------------------------------
    def _learn(self, episode_id: str, *, request_id: str | None = None) -> Iterator[Any]:
        try:
            info, arrays = yield self.ltm.get(episode_id)
        except LtmError as exc:
            self.bb.error("episode_unavailable", str(exc), request_id=request_id)
            return []
        # what the teacher said was written stays in LTM for evaluation; a skill must find the meaning itself
        meta = {k: v for k, v in info.get("meta", {}).items() if not k.startswith("teacher_")}
        ep = Episode(id=episode_id, kind=info["kind"], meta=meta, arrays=arrays)
        ids = []
        takers = [s for s in self.skills.values() if ep.kind in s.episode_kinds]
        if not takers:
            self.publish_event("label_needed", {"episode": episode_id, "reason": f"no skill learns {ep.kind!r}"},
                               request_id=request_id)
        for skill in takers:
            use_memory = getattr(skill, MEMORY_HOOK, None)
            view = (yield from self._memory_view(skill, ep, request_id)) if callable(use_memory) else None
            t0 = time.perf_counter()
            try:
                if callable(use_memory):
                    use_memory(view)
                learned = skill.learn(ep)
            except (SkillError, ValueError) as exc:
                # the demonstration stays in episodic LTM, unlabelled: nothing recorded is lost
                self.bb.error("learning_failed", f"skill {skill.name!r} could not learn from {episode_id}: {exc}",
                              request_id=request_id)
                self.publish_event("label_needed", {"episode": episode_id, "skill": skill.name,
                                                    "reason": str(exc)}, request_id=request_id)
                continue
            except Exception as exc:  # a bug in the skill: report it, keep the episode, answer the teacher
                self.bb.error("learning_crashed", f"skill {skill.name!r} on {episode_id}: {exc}\n"
                              f"{traceback.format_exc(limit=4)}", request_id=request_id)
                self.publish_event("label_needed", {"episode": episode_id, "skill": skill.name,
                                                    "reason": f"the skill failed: {exc}",
                                                    "text": f"I could not learn from {episode_id}: {exc}"},
                                   request_id=request_id)
                continue
            dt = time.perf_counter() - t0
            if view is not None:  # the skill learned with these models' arrays: later views list them without
                self._memory_given.setdefault(skill.name, set()).update(view.fetched)
            arrays_out = dict(learned.arrays)
            for name, png in learned.figures.items():
                arrays_out[PNG_PREFIX + name] = np.frombuffer(png, dtype=np.uint8)
            meta = json_safe({**learned.meta, "confidence": learned.confidence, "evidence": learned.evidence,
                              "learning_s": dt, "episode": episode_id, **_person_of(info)})
            status = "labelled" if learned.label is not None else "unlabelled"
            try:
                mid = yield self.ltm.put("procedural", "behaviour_model", meta=meta, arrays=arrays_out,
                                         label=learned.label, status=status, skill=skill.name, parent=episode_id)
                ids.append(mid)
                self.learned += 1
                if learned.label is not None:
                    yield self.ltm.put("semantic", "label", meta={"model": mid, "confidence": learned.confidence,
                                                                  "skill": skill.name, **_person_of(info)},
                                       label=learned.label, skill=skill.name, parent=mid)
                    yield self.ltm.relabel(episode_id, learned.label)
            except LtmError as exc:
                self.bb.error("model_not_stored", f"skill {skill.name!r} learned from {episode_id} but LTM did "
                              f"not take it: {exc}", request_id=request_id)
                self.publish_event("label_needed", {"episode": episode_id, "skill": skill.name,
                                                    "reason": f"long-term memory did not store the model: {exc}"},
                                   request_id=request_id)
                continue
            self.log_work(request_id, "%s learned %s from %s in %.0f ms: %s (confidence %.2f)", skill.name, mid,
                          episode_id, dt * 1e3, learned.label or "no label", learned.confidence)
            if learned.label is not None:
                self.publish_event("model_learned", {"model": mid, "episode": episode_id, "label": learned.label,
                                                     "confidence": learned.confidence, "skill": skill.name,
                                                     "learning_s": dt, "evidence": _brief(learned.evidence)},
                                   request_id=request_id)
            else:
                self.publish_event("label_needed", {
                    "model": mid, "episode": episode_id, "skill": skill.name, "confidence": learned.confidence,
                    "evidence": _brief(learned.evidence),
                    "text": f"I learned a movement ({mid}) but could not tell what it means: "
                            f"`isac memory relabel {mid} LABEL` teaches me"}, request_id=request_id)
        return ids

    def _memory_view(self, skill: Skill, episode: Episode, request_id: str | None) -> Iterator[Any]:
        """The view of long-term memory a skill's memory hook is given before it learns ``episode``
        (:class:`~isac_arch.skills.MemoryView`): the skill's labelled behaviour models that the episode's person
        taught, listed as they stand now (but those learned from this episode before); None when no person is
        named or LTM does not answer.

        A model's arrays (those the skill's ``memory_arrays`` names; all but its pictures if none) are fetched
        until a learning with them succeeded, then no more: the skill keeps what it needs of them. The requests
        go out together, :data:`MEMORY_FETCH_BATCH` at a time, and the loop goes on while they are answered."""
        person = episode.meta.get("person")
        if not isinstance(person, str) or not person:
            return None
        try:
            entries = yield self.ltm.list(memory="procedural", kind="behaviour_model", skill=skill.name,
                                          status="labelled", person=person, meta=False)
            # a model learned before from this very episode (learned again: `executive.query learn`) is no evidence
            models = [MemoryModel(str(e["id"]), str(e["label"]), person, float(e["created"]))
                      for e in entries if e.get("label") and e.get("parent") != episode.id]
            given = self._memory_given.get(skill.name, set())
            new = [m for m in models if (m.id, m.created) not in given]
            wanted = tuple(getattr(skill, "memory_arrays", ()) or ())
            arrays: dict[str, dict[str, np.ndarray]] = {}
            for i in range(0, len(new), MEMORY_FETCH_BATCH):
                chunk = new[i:i + MEMORY_FETCH_BATCH]
                got = yield self.gather([self.ltm.get(m.id, skip_prefix=PNG_PREFIX) for m in chunk])
                for m, (_, a) in zip(chunk, got):
                    arrays[m.id] = {k: v for k, v in a.items() if not wanted or k in wanted}
        except (LtmError, QueryFailed) as exc:
            self.bb.error("memory_unavailable", f"skill {skill.name!r} learns {episode.id} without {person}'s "
                          f"models: long-term memory did not give them ({exc})", request_id=request_id)
            return None
        return _FetchedView(person, skill.name, models, arrays)

    def _label_changed(self, d: dict[str, Any]) -> Iterator[Any]:
        """A person relabelled a behaviour model: its episode and the semantic memory follow."""
        try:
            info, _ = yield self.ltm.get(d["id"], arrays=False)
            if info.get("parent"):
                yield self.ltm.relabel(info["parent"], d["label"])
            yield self.ltm.put("semantic", "label", meta={"model": d["id"], "confidence": 1.0, "skill": d.get("skill"),
                                                          "source": "person", "old_label": d.get("old_label")},
                               label=d["label"], skill=d.get("skill"), parent=d["id"])
            self.publish_event("model_learned", {"model": d["id"], "episode": info.get("parent"),
                                                 "label": d["label"], "confidence": 1.0, "skill": d.get("skill"),
                                                 "source": "person"})
        except LtmError as exc:
            self.bb.error("relabel_incomplete", f"relabelled {d['id']} but could not update its episode or "
                          f"semantic memory: {exc}")

    # -- generation stage ----------------------------------------------------------------------------------
    def _respond(self, task: Task, ok: bool, text: str, **data: Any) -> None:
        self.log_work(task.request_id, "answered %s after %.2f s: %s", "ok" if ok else "NOT ok",
                      time.time() - task.started, text)
        self.publish_event("response", {"ok": ok, "text": text, "command": task.command,
                                        "results": task.results, **data}, request_id=task.request_id)
        self.spawn(self._forget(task))

    def _enter(self, task: Task, state: str) -> None:
        """``task`` is in ``state`` now: said on ``executive/state`` (a viewer's, a recording's)."""
        task.state = state
        self.bb.publish(self.bb.key("executive.state"), ExecutiveState(
            state=state, command=task.command or None, request_id=task.request_id, goal=task.index,
            goals=len(task.goals), queued=len(self.tasks)))

    def _say_plan(self, exec_id: str, task: Task, goal: Goal, plan: Plan) -> None:
        """The plan's tool path on ``plan/path``, at most :data:`PLAN_PATH_POINTS` points of it. A plan with no tool
        path (a skill that plans joints only: its tip is NaN) has none to say."""
        tip = np.asarray(plan.tip, float)
        keep = np.flatnonzero(np.isfinite(tip).all(axis=1)) if tip.ndim == 2 else np.zeros(0, int)
        if not keep.size:
            return
        idx = keep[_spread(keep.size, PLAN_PATH_POINTS)]
        self.bb.publish(self.bb.key("plan.path"), PlanPath(
            id=exec_id, words=goal.words, request_id=task.request_id,
            t=np.asarray(plan.t, float)[idx].tolist(), tip=np.asarray(plan.tip, float)[idx].tolist(),
            contact=np.asarray(plan.tool_contact, bool)[idx].tolist()))

    def _say_latent(self, exec_id: str, task: Task, goal: Goal, plan: Plan) -> None:
        """The plan's latent trajectories (those its skill gave) on ``plan/latent``, at most
        :data:`PLAN_LATENT_POINTS` points each; a track that cannot be said (not finite) is left out."""
        tracks = []
        for tr in plan.latent:
            t, z = np.asarray(tr.get("t", []), float), np.asarray(tr.get("z", []), float)
            if z.ndim != 2 or len(t) != len(z) or not len(t) or not (np.isfinite(t).all() and np.isfinite(z).all()):
                continue
            idx = _spread(len(t), PLAN_LATENT_POINTS)
            tracks.append(LatentTrack(name=str(tr.get("name") or len(tracks)), t=t[idx].tolist(),
                                      z=z[idx].tolist()))
        if tracks:
            self.bb.publish(self.bb.key("plan.latent"), PlanLatent(id=exec_id, words=goal.words,
                                                                   request_id=task.request_id, tracks=tracks))

    def _next_task(self) -> None:
        if self.current is None and self.tasks:
            self.current = self.tasks.popleft()
            self.spawn(self._run(self.current), then=self._task_ended)

    def _task_ended(self, value: Any, exc: BaseException | None) -> None:
        task, self.current, self._exec = self.current, None, None
        if task is not None:
            if isinstance(exc, _Failed):
                self.bb.error(exc.code, str(exc), request_id=task.request_id)
                self._respond(task, False, str(exc))
            elif exc is not None:  # a bug: the command still gets its answer
                self.bb.error("command_crashed", f"{type(exc).__name__}: {exc}\n"
                              f"{''.join(traceback.format_exception(exc, limit=4))}", request_id=task.request_id)
                self._respond(task, False, f"I could not finish '{task.command}': {type(exc).__name__}: {exc}")
            self._enter(task, "idle")
        self._next_task()

    def _find_call(self, skill: str, label: str) -> Any:
        """The request for the id of the newest labelled behaviour model for ``label`` (None: there is none)."""
        return self.ltm.list(memory="procedural", kind="behaviour_model", skill=skill, label=label,
                             status="labelled", newest_first=True, limit=1).then(
            lambda found: found[0]["id"] if found else None)

    def _find_model(self, skill: str, label: str) -> Iterator[Any]:
        """The id of the newest labelled behaviour model for ``label``, without fetching its arrays."""
        return (yield self._find_call(skill, label))

    def _run(self, task: Task) -> Iterator[Any]:
        """One command: its models checked, then goal after goal; raises :class:`_Failed` to answer it as a failure."""
        yield from self._retrieving(task)
        for task.index, g in enumerate(task.goals):
            yield from self._goal(task, g)
        done = ", ".join(r["words"] for r in task.results)
        notes = "".join(f"; {n}" for n in dict.fromkeys(r["note"] for r in task.results if r.get("note")))
        saved = [f for r in task.results for f in r.get("saved", [])]
        self._respond(task, True, f"done: {done}{notes}" + (f"; saved {saved[-1]}" if saved else ""),
                      duration_s=time.time() - task.started)

    def _goal(self, task: Task, g: dict[str, Any]) -> Iterator[Any]:
        """One goal of a command, its states in order; raises :class:`_Failed` to answer the command as a failure."""
        skill = self.skills[g["skill"]]
        goal = Goal(g["action"], g["object"], g.get("modifiers", {}), g.get("words", ""))
        timing: dict[str, float] = {}
        actuator, models, plan = yield from self._planning(task, skill, goal, timing)
        rehearsal, res = yield from self._rehearsing(task, skill, goal, plan, actuator["q"], models, timing)
        if plan.before:  # what the skill needs done before the arm moves (e.g. a new sheet)
            yield from self._observer_actions(plan.before, res, into="before")
        if plan.note:
            res["note"] = plan.note
        done = yield from self._handing_over(task, goal, plan, rehearsal, actuator["q"])
        report = yield from self._executing(task, goal, done, res)
        execution, outcome = yield from self._assessing(task, skill, goal, plan, report, res)
        yield from self._storing(task, g, skill, models, plan, outcome, res)
        if not outcome.ok:
            raise _Failed("execution_failed", f"'{goal.words}' failed: {outcome.reason or execution.reason}")

    # -- the states of a command, in the order of STATES ---------------------------------------------------
    def _retrieving(self, task: Task) -> Iterator[Any]:
        """Every model of every goal looked up before anything moves; the ids found go to ``task.model_ids``.

        The lookups go out together (:meth:`~isac_arch.agent.Agent.gather`): a command of 20 objects costs one
        round trip to LTM, not 20. Raises :class:`_Failed` naming every missing skill and model, or an
        unreachable LTM.
        """
        self._enter(task, "retrieving")
        missing, wanted = [], {}  # (skill, label) -> the words that asked for it
        for g in task.goals:
            skill = self.skills.get(g["skill"])
            if skill is None:
                missing.append(f"the skill {g['skill']!r} is not installed")
                continue
            # the object as it was said ("write one hundred and five": "one hundred and five")
            said = g["words"].split(maxsplit=1)[-1] if g.get("words") else g["object"]
            for label in skill.expand(Goal(g["action"], g["object"], g.get("modifiers", {}))):
                wanted.setdefault((skill.name, label), said)
        pairs = list(wanted)
        untaught: dict[str, list[str]] = {}  # the words said -> their labels without a model
        try:
            found = yield self.gather(self._find_call(s, lab) for s, lab in pairs)
            for (skill_name, label), model_id in zip(pairs, found):
                for other in ([] if model_id is not None else self.skills[skill_name].stand_ins(label)):
                    model_id = yield from self._find_model(skill_name, other)  # one shape, another name
                    if model_id is not None:
                        break
                if model_id is not None:
                    task.model_ids[(skill_name, label)] = model_id
                else:
                    untaught.setdefault(wanted[(skill_name, label)], []).append(label)
        except LtmError as exc:
            raise _Failed("ltm_unavailable", f"I cannot reach my long-term memory: {exc}") from None
        for word, labels in untaught.items():  # each word said once, with every label it lacks
            missing.append(f"I have no behaviour model for '{word}' yet: teach me one" if labels == [word] else
                           f"I have no behaviour model for '{word}' yet: teach me "
                           + ", ".join(f"one (label {lab})" for lab in labels))
        if missing:
            raise _Failed("no_model", "; ".join(dict.fromkeys(missing)))

    def _planning(self, task: Task, skill: Skill, goal: Goal, timing: dict[str, float]) -> Iterator[Any]:
        """The actuator's state, the goal's models and the skill's plan; :class:`_Failed` if the arm is stopped.

        Returns ``(actuator_state, models, plan)``; fills ``timing["retrieve_s"]`` and ``timing["plan_s"]``.
        """
        t0 = time.perf_counter()
        self._enter(task, "planning")
        try:
            # the arm's state and the goal's models asked for together
            state, *models = yield self.gather([self.call("actuator.query", "state", timeout=5.0),
                                               *self._model_calls(task, skill, goal)])
            if not state.ok:
                raise QueryFailed(state.error or "actuator state unavailable")
            if state.data.get("estopped"):
                # nothing would move: say so now, rather than rehearse, hand over and find nothing done
                raise _Failed("arm_stopped", f"I cannot {goal.words}: the arm is stopped ({state.data['estopped']}); "
                              "`isac reset` clears it. Nothing moved")
            timing["retrieve_s"] = time.perf_counter() - t0
            # the arm's state, and where this goal stands in its command (a skill lays out the goals of one
            # command together: a skill may lay out the objects of one command together)
            context = {**state.data, "command": {"index": task.index, "goals": len(task.goals),
                                                 "text": task.command}}
            plan = skill.plan(goal, models, context)
        except (SkillError, QueryFailed, LtmError, ValueError) as exc:
            raise _Failed("planning_failed", f"could not plan '{goal.words}': {exc}") from None
        timing["plan_s"] = time.perf_counter() - t0 - timing["retrieve_s"]
        self.log_work(task.request_id, "planned %r: %.2f s of movement from %d model(s), in %.0f ms", goal.words,
                      float(plan.t[-1] - plan.t[0]) if len(plan.t) else 0.0, len(models),
                      1e3 * (timing["retrieve_s"] + timing["plan_s"]))
        return state.data, models, plan

    def _rehearsing(self, task: Task, skill: Skill, goal: Goal, plan: Plan, q0: list[float],
                    models: list[StoredModel], timing: dict[str, float]) -> Iterator[Any]:
        """Internal rehearsal: the plan in a private copy of the simulation, judged by the skill (Figure 9).

        Returns ``(reply, res)``: the rehearsal's reply, and the goal's entry it opens in ``task.results``;
        fills ``timing["rehearse_s"]`` and ``timing["assess_s"]``.
        """
        t0 = time.perf_counter()
        self._enter(task, "rehearsing")
        try:
            r = yield self.call("rehearsal.query", "rehearse", {"q0": q0, "observers": list(skill.observers)},
                                arrays=plan_arrays(plan), timeout=60.0)
        except QueryFailed as exc:
            raise _Failed("rehearsal_failed", f"could not rehearse '{goal.words}': {exc}") from None
        if not r.ok:
            raise _Failed("rehearsal_failed", f"rehearsal of '{goal.words}' failed: {r.error}")
        reh = _rehearsal(r.data, {k: v.to_numpy() for k, v in r.arrays.items()})
        timing["rehearse_s"] = time.perf_counter() - t0
        verdict = skill.assess(goal, plan, reh)
        timing["assess_s"] = time.perf_counter() - t0 - timing["rehearse_s"]
        self.log_work(task.request_id, "rehearsed %r in %.0f ms: %s", goal.words, 1e3 * timing["rehearse_s"],
                      "passed" if verdict.ok else f"refused ({verdict.reason})")
        if not verdict.ok:
            raise _Failed("rehearsal_rejected",
                          f"I will not {goal.words}: the rehearsal showed {verdict.reason}; nothing moved")
        res: dict[str, Any] = {"words": goal.words, "plan_s": timing["retrieve_s"] + timing["plan_s"],
                               "rehearsal": verdict.data, "models": [m.id for m in models], "timing": timing,
                               "rehearsal_tracking_rms_mm": r.data.get("tracking_rms_mm")}
        task.results.append(res)
        return r, res

    def _handing_over(self, task: Task, goal: Goal, plan: Plan, rehearsal: Reply, q0: list[float]) -> Iterator[Any]:
        """The plan to working memory, and its execution to the routine loop, both at once.

        The routine loop is given the plan's arrays with the request (so that it need not fetch from working
        memory what the executive has in hand: two round trips fewer before the arm moves); working memory
        keeps the plan for whoever looks (``isac call wms items``). Returns the :class:`Future` the execution's
        end sets (``self._exec`` holds it until then).
        """
        self._enter(task, "handing_over")
        task_arrays = plan_arrays(plan)
        if "q_solved" in rehearsal.arrays:  # the rehearsal solved the joint reference: the routine loop reuses it
            task_arrays["q_solved"] = rehearsal.arrays["q_solved"].to_numpy()
        exec_id = f"{task.request_id}:{task.index}"
        duration = float(plan.t[-1] - plan.t[0]) if len(plan.t) else 0.0
        done = self.future(timeout=duration + self.execution_slack_s, what=f"the execution of '{goal.words}'")
        self._exec = (exec_id, done)
        self._say_plan(exec_id, task, goal, plan)
        self._say_latent(exec_id, task, goal, plan)
        self.spawn(self._put_plan(task, goal, task_arrays))
        try:
            ack = yield self.call("routine.query", "execute", {"id": exec_id, "q0": q0, "wms_key": "plan"},
                                  arrays=task_arrays, timeout=10.0)
        except QueryFailed as exc:
            raise _Failed("execution_failed", f"the routine loop did not take '{goal.words}': {exc}") from None
        if not ack.ok:
            raise _Failed("execution_failed", f"the routine loop refused '{goal.words}': {ack.error}")
        return done

    def _executing(self, task: Task, goal: Goal, done: Future, res: dict[str, Any]) -> Iterator[Any]:
        """The routine loop's report at the execution's end (its figures go to ``res``), or :class:`_Failed`."""
        self._enter(task, "executing")
        try:
            report = yield done
        except (TimeoutError, _PeerLost) as exc:
            try:  # the routine loop is gone or stuck: make sure it does not go on by itself
                yield self.call("routine.query", "abort", timeout=2.0)
            except QueryFailed:
                pass
            raise _Failed("execution_lost", f"'{goal.words}' did not finish: {exc}; the routine loop was told "
                          "to abort") from None
        finally:
            self._exec = None
        res.update({k: report.get(k) for k in ("ok", "tracking_rms_mm", "duration_s", "first_setpoint_latency_s",
                                               "reason", "t_sim_from", "t_sim_to")})
        self.log_work(task.request_id, "executed %r: %s, %.2f s, tracking %s mm", goal.words,
                      "ok" if report.get("ok") else f"failed ({report.get('reason')})",
                      float(report.get("duration_s") or 0.0), report.get("tracking_rms_mm"))
        return report

    def _assessing(self, task: Task, skill: Skill, goal: Goal, plan: Plan, report: dict[str, Any],
                   res: dict[str, Any]) -> Iterator[Any]:
        """The skill judges what happened, from what its observers saw, and its actions run.

        Returns ``(execution, outcome)``; the outcome, the actions' results and any errors go to ``res``.
        """
        self._enter(task, "assessing")
        observations = yield from self._observations(skill, report, res)
        execution = Execution(ok=bool(report.get("ok")), reason=str(report.get("reason") or ""), report=report,
                              observations=observations)
        try:
            outcome = skill.outcome(goal, plan, execution)
        except Exception as exc:  # a bug in the skill: the execution is still stored, as failed
            outcome = Outcome(ok=False, reason=f"the skill could not judge it: {type(exc).__name__}: {exc}")
        res.update({"outcome_ok": outcome.ok, "outcome": outcome.data})
        yield from self._observer_actions(outcome.actions, res)
        return execution, outcome

    def _storing(self, task: Task, g: dict[str, Any], skill: Skill, models: list[StoredModel], plan: Plan,
                 outcome: Outcome, res: dict[str, Any]) -> Iterator[Any]:
        """The execution, as judged, to episodic LTM (its id in ``res["execution"]``); a failure is reported."""
        self._enter(task, "storing")
        outcome_arrays = {**outcome.arrays, **plan_arrays(plan)}
        try:
            res["execution"] = yield self.ltm.put(
                "episodic", "execution", meta={"command": task.command, "goal": g, **json_safe(res)},
                arrays=outcome_arrays, label=g["object"], status="succeeded" if outcome.ok else "failed",
                skill=skill.name, parent=models[0].id if models else None)
        except LtmError as exc:
            self.bb.error("outcome_not_stored", str(exc), request_id=task.request_id)

    # -- what the states ask of other agents ---------------------------------------------------------------
    def _model_calls(self, task: Task, skill: Skill, goal: Goal) -> Iterator[Any]:
        """The requests for the goal's behaviour models (found by :meth:`_retrieving`) from procedural LTM,
        without their pictures (the plan needs none); each gives a :class:`StoredModel`."""
        for lab in skill.expand(goal):
            model_id = task.model_ids.get((skill.name, lab))
            if model_id is not None:
                yield self.ltm.get(model_id, skip_prefix=PNG_PREFIX).then(
                    lambda got: StoredModel(id=got[0]["id"], label=got[0]["label"], meta=got[0].get("meta", {}),
                                            arrays=got[1]))

    def _put_plan(self, task: Task, goal: Goal, arrays: dict[str, np.ndarray]) -> Iterator[Any]:
        """The plan to working memory, whence the routine loop runs it; ``True`` if working memory took it."""
        try:
            w = yield self.call("wms.query", "put", {"key": "plan", "kind": "planned_trajectory", "priority": 1.0,
                                                     "value": {"goal": goal.words, "request_id": task.request_id}},
                                arrays=arrays, timeout=5.0)
            in_wms = bool(w.ok)
        except QueryFailed:
            in_wms = False
        if not in_wms:
            self.bb.error("wms_unavailable", "working memory did not take the plan (the routine loop has it "
                          "from the executive)", request_id=task.request_id)
        return in_wms

    def _observations(self, skill: Skill, report: dict[str, Any], res: dict[str, Any]) -> Iterator[Any]:
        """What each of the skill's observers saw during the execution, by name; an unread one goes to ``res``."""
        observations: dict[str, dict[str, Any]] = {}
        for name in skill.observers:
            try:
                o = yield self.call("actuator.query", "observe", {
                    "observer": name, "op": "read",
                    "args": {"t_from": report.get("t_sim_from"), "t_to": report.get("t_sim_to")}}, timeout=10.0)
                if o.ok:
                    observations[name] = o.data
                else:
                    res.setdefault("observation_errors", {})[name] = o.error
            except QueryFailed as exc:
                res.setdefault("observation_errors", {})[name] = str(exc)
        return observations

    def _observer_actions(self, actions: list[ObserverAction], res: dict[str, Any], *,
                          into: str = "actions") -> Iterator[Any]:
        """Observer actions (a plan's ``before``, an outcome's), run in order; their results go to ``res[into]``,
        saved files to ``res["saved"]``, errors to ``res[into + "_errors"]``."""
        for act in actions:
            try:
                a = yield self.call("actuator.query", "observe", {"observer": act.observer, "op": act.op,
                                                                  "args": act.args}, timeout=10.0)
                if a.ok:
                    res.setdefault(into, {})[f"{act.observer}.{act.op}"] = a.data
                    if isinstance(a.data, dict) and a.data.get("path"):  # a file the action saved
                        res.setdefault("saved", []).append(a.data["path"])
                else:
                    res.setdefault(into.removesuffix("s") + "_errors", {})[f"{act.observer}.{act.op}"] = a.error
            except QueryFailed as exc:
                res.setdefault(into.removesuffix("s") + "_errors", {})[f"{act.observer}.{act.op}"] = str(exc)

    # -- queries ------------------------------------------------------------------------------------------
    def op_state(self, args: dict[str, Any], arrays: dict[str, Any]) -> dict[str, Any]:
        t = self.current
        return {"current": None if t is None else {"command": t.command, "index": t.index, "state": t.state,
                                                   "request_id": t.request_id},
                "state": "idle" if t is None else t.state,
                "queued": len(self.tasks), "models_learned": self.learned, "waiting_requests": self.waiting}

    def op_skills(self, args: dict[str, Any], arrays: dict[str, Any]) -> dict[str, Any]:
        return {"skills": [c.describe() for c in self.skill_classes.values()]}

    def op_learn(self, args: dict[str, Any], arrays: dict[str, Any]) -> Iterator[Any]:
        """Learn (again) from a stored episode, e.g. after a skill was installed."""
        ids = yield from self._learn(str(args["episode"]))
        return {"models": ids}


class _FetchedView:
    """A :class:`~isac_arch.skills.MemoryView` of what the executive fetched from LTM for one learning: the
    person's labelled models and the arrays of those the skill has not learned with yet (``fetched``)."""

    def __init__(self, person: str, skill: str, models: list[MemoryModel], arrays: dict[str, dict[str, np.ndarray]]):
        self.person, self.skill = person, skill
        self._models, self._arrays = models, arrays
        self.fetched = {(m.id, m.created) for m in models if m.id in arrays}

    def models(self) -> list[MemoryModel]:
        return list(self._models)

    def arrays(self, model_id: str) -> dict[str, np.ndarray] | None:
        return self._arrays.get(model_id)


def _rehearsal(data: dict[str, Any], a: dict[str, np.ndarray]) -> Rehearsal:
    return Rehearsal(t=a.get("t", np.zeros(0)), q=a.get("q", np.zeros((0, 0))), tip=a.get("tip", np.zeros((0, 3))),
                     contact=a.get("contact", np.zeros(0, bool)), problems=list(data.get("problems", [])),
                     observations=dict(data.get("observations", {})))


def _brief(evidence: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in evidence.items() if isinstance(v, (str, int, float, bool)) or k in ("scores",)}


def _person_of(episode: dict[str, Any]) -> dict[str, Any]:
    """``{"person": NAME}`` of the person who taught ``episode`` (an LTM entry dict), or ``{}`` if unnamed: the
    models learned from it and their labels carry it (``isac memory ls --by NAME``)."""
    person = (episode.get("meta") or {}).get("person")
    return {"person": person} if isinstance(person, str) and person else {}


def _spread(n: int, most: int) -> np.ndarray:
    """At most ``most`` indices of ``n`` samples, evenly spread, the first and the last among them (a viewer's)."""
    return np.unique(np.linspace(0, n - 1, min(n, most)).round().astype(int))
