"""The central executive: the deliberative loop (learning, planning) and the hand-over to the routine loop.

Learning stage (paper, Figures 6–7): ``episode_stored`` → fetch the episode from episodic LTM → every skill
that learns from that kind of episode learns a behaviour model → the model goes to procedural LTM (labelled
or not), its label to semantic LTM → ``model_learned`` (or ``label_needed``, when no skill was confident).

Generation stage (Figures 8–9): ``goal`` (from the goal agent) → retrieve the labelled models from LTM (a
missing one is answered at once and nothing moves) → the skill plans → internal rehearsal in a private
simulation, judged by the skill → the plan goes to working memory and the routine loop executes it →
``execution_done`` → the outcome goes to episodic LTM → the next goal, or the ``response``.
The executive never waits on the arm: a task is a small state machine advanced by events.
"""

from __future__ import annotations

import time
import traceback
from collections import deque
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..agent import Agent
from ..blackboard import Incoming, QueryFailed
from ..memory.client import LtmClient, LtmError
from ..messages import Event, json_safe
from ..skills import Episode, Goal, Plan, Rehearsal, SkillError, StoredModel, discover_skills

__all__ = ["CentralExecutiveAgent", "plan_arrays"]

#: figures a skill returns are stored with the model as uint8 arrays named ``png_<name>``
PNG_PREFIX = "png_"


def plan_arrays(plan: Plan) -> dict[str, np.ndarray]:
    out = {"t": np.asarray(plan.t, float), "q": np.asarray(plan.q, float), "tip": np.asarray(plan.tip, float),
           "pen_down": np.asarray(plan.pen_down, bool)}
    if plan.force is not None:
        out["force"] = np.asarray(plan.force, float)
    return out


@dataclass
class Task:
    request_id: str | None
    command: str
    goals: list[dict[str, Any]]
    index: int = 0
    started: float = field(default_factory=time.time)
    results: list[dict[str, Any]] = field(default_factory=list)
    plan: Plan | None = None
    models: list[StoredModel] = field(default_factory=list)
    t_first_setpoint: float | None = None


class CentralExecutiveAgent(Agent):
    role = "central executive: learning and planning, with LTM and internal rehearsal"
    reads = ("event",)
    writes = ("event", "error", "ltm.query", "wms.query", "actuator.query", "rehearsal.query", "routine.query")
    serves = ("executive.query", "skills.query")

    def setup(self) -> None:
        self.skill_classes = discover_skills()
        self.skills = {n: c(self.cfg.skills.get(n, {})) for n, c in self.skill_classes.items()}
        self.ltm = LtmClient(self.bb, timeout=float(self.params.get("ltm_timeout_s", 20.0)))
        self.tasks: deque[Task] = deque()
        self.current: Task | None = None
        self.learned = 0

    # -- events ------------------------------------------------------------------------------------------
    def on_message(self, msg: Incoming) -> None:
        p = msg.payload
        if not isinstance(p, Event):
            return
        if p.name == "episode_stored":
            self.learn(p.data["id"], request_id=p.request_id)
        elif p.name == "goal":
            self.tasks.append(Task(p.request_id, p.data.get("command", ""), list(p.data.get("goals", []))))
            if self.current is None:
                self._next_task()
        elif p.name == "execution_done" and self.current is not None and p.request_id == self._exec_id():
            self._execution_done(p.data)
        elif p.name == "label_changed" and p.data.get("kind") == "behaviour_model" and p.data.get("label"):
            self._label_changed(p.data)

    # -- learning stage ------------------------------------------------------------------------------------
    def learn(self, episode_id: str, *, request_id: str | None = None) -> list[str]:
        try:
            info, arrays = self.ltm.get(episode_id)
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
            t0 = time.perf_counter()
            try:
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
            arrays_out = dict(learned.arrays)
            for name, png in learned.figures.items():
                arrays_out[PNG_PREFIX + name] = np.frombuffer(png, dtype=np.uint8)
            meta = json_safe({**learned.meta, "confidence": learned.confidence, "evidence": learned.evidence,
                              "learning_s": dt, "episode": episode_id})
            status = "labelled" if learned.label is not None else "unlabelled"
            mid = self.ltm.put("procedural", "behaviour_model", meta=meta, arrays=arrays_out,
                               label=learned.label, status=status, skill=skill.name, parent=episode_id)
            ids.append(mid)
            self.learned += 1
            if learned.label is not None:
                self.ltm.put("semantic", "label", meta={"model": mid, "confidence": learned.confidence,
                                                        "skill": skill.name},
                             label=learned.label, skill=skill.name, parent=mid)
                self.ltm.relabel(episode_id, learned.label)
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

    def _label_changed(self, d: dict[str, Any]) -> None:
        """A person relabelled a behaviour model: its episode and the semantic memory follow."""
        try:
            info, _ = self.ltm.get(d["id"], arrays=False)
            if info.get("parent"):
                self.ltm.relabel(info["parent"], d["label"])
            self.ltm.put("semantic", "label", meta={"model": d["id"], "confidence": 1.0, "skill": d.get("skill"),
                                                    "source": "person", "old_label": d.get("old_label")},
                         label=d["label"], skill=d.get("skill"), parent=d["id"])
            self.publish_event("model_learned", {"model": d["id"], "episode": info.get("parent"),
                                                 "label": d["label"], "confidence": 1.0, "skill": d.get("skill"),
                                                 "source": "person"})
        except LtmError as exc:
            self.bb.error("relabel_incomplete", f"relabelled {d['id']} but could not update its episode or "
                          f"semantic memory: {exc}")

    # -- generation stage ----------------------------------------------------------------------------------
    def _exec_id(self) -> str:
        t = self.current
        return f"{t.request_id}:{t.index}" if t else ""

    def _respond(self, task: Task, ok: bool, text: str, **data: Any) -> None:
        self.publish_event("response", {"ok": ok, "text": text, "command": task.command,
                                        "results": task.results, **data}, request_id=task.request_id)

    def _fail(self, task: Task, code: str, text: str) -> None:
        self.bb.error(code, text, request_id=task.request_id)
        self._respond(task, False, text)
        self.current = None
        self._next_task()

    def _find_model(self, skill: str, label: str) -> str | None:
        """The id of the newest labelled behaviour model for ``label``, without fetching its arrays."""
        found = self.ltm.list(memory="procedural", kind="behaviour_model", skill=skill, label=label,
                              status="labelled", newest_first=True, limit=1)
        return found[0]["id"] if found else None

    def _model_for(self, skill: str, label: str) -> StoredModel | None:
        model_id = self._find_model(skill, label)
        if model_id is None:
            return None
        info, arrays = self.ltm.get(model_id)
        arrays = {k: v for k, v in arrays.items() if not k.startswith(PNG_PREFIX)}
        return StoredModel(id=info["id"], label=info["label"], meta=info.get("meta", {}), arrays=arrays)

    def _next_task(self) -> None:
        while self.current is None and self.tasks:
            task = self.tasks.popleft()
            # every model of every goal is checked before anything moves
            missing = []
            for g in task.goals:
                skill = self.skills.get(g["skill"])
                if skill is None:
                    missing.append(f"the skill {g['skill']!r} is not installed")
                    continue
                for label in skill.expand(Goal(g["action"], g["object"], g.get("modifiers", {}))):
                    if self._find_model(skill.name, label) is None:
                        word = g["words"].split()[-1] if g.get("words") else label
                        missing.append(f"I have no behaviour model for '{word}' yet: teach me one"
                                       + (f" (label {label})" if word != label else ""))
            if missing:
                self.bb.error("no_model", "; ".join(dict.fromkeys(missing)), request_id=task.request_id)
                self._respond(task, False, "; ".join(dict.fromkeys(missing)))
                continue
            self.current = task
            self._start_goal()

    def _start_goal(self) -> None:
        task = self.current
        assert task is not None
        if task.index >= len(task.goals):
            done = ", ".join(r["words"] for r in task.results)
            self._respond(task, True, f"done: {done}" + (f"; page saved to {task.results[-1].get('page')}"
                                                         if task.results and task.results[-1].get("page") else ""),
                          duration_s=time.time() - task.started)
            self.current = None
            self._next_task()
            return
        g = task.goals[task.index]
        skill = self.skills[g["skill"]]
        goal = Goal(g["action"], g["object"], g.get("modifiers", {}), g.get("words", ""))
        t0 = time.perf_counter()
        timing: dict[str, float] = {}
        try:
            state = self.bb.request(self.bb.key("actuator.query"), "state", timeout=5.0)
            if not state.ok:
                raise QueryFailed(state.error or "actuator state unavailable")
            models = [self._model_for(skill.name, lab) for lab in skill.expand(goal)]
            timing["retrieve_s"] = time.perf_counter() - t0
            plan = skill.plan(goal, [m for m in models if m is not None], dict(state.data))
        except (SkillError, QueryFailed, LtmError, ValueError) as exc:
            self._fail(task, "planning_failed", f"could not plan '{goal.words}': {exc}")
            return
        t_plan = time.perf_counter() - t0
        timing["plan_s"] = t_plan - timing["retrieve_s"]
        # internal rehearsal: a private copy of the simulation, judged by the skill (Figure 9)
        try:
            r = self.bb.request(self.bb.key("rehearsal.query"), "rehearse", {"q0": state.data["q"]},
                                arrays=plan_arrays(plan), timeout=60.0)
        except QueryFailed as exc:
            self._fail(task, "rehearsal_failed", f"could not rehearse '{goal.words}': {exc}")
            return
        if not r.ok:
            self._fail(task, "rehearsal_failed", f"rehearsal of '{goal.words}' failed: {r.error}")
            return
        reh = _rehearsal(r.data, {k: v.to_numpy() for k, v in r.arrays.items()})
        timing["rehearse_s"] = time.perf_counter() - t0 - t_plan
        verdict = skill.assess(goal, plan, reh)
        timing["assess_s"] = time.perf_counter() - t0 - t_plan - timing["rehearse_s"]
        if not verdict.ok:
            self._fail(task, "rehearsal_rejected",
                       f"I will not {goal.words}: the rehearsal showed {verdict.reason}; nothing moved")
            return
        task.plan, task.models = plan, [m for m in models if m is not None]
        task.results.append({"words": goal.words, "plan_s": t_plan, "rehearsal": verdict.data,
                             "models": [m.id for m in task.models], "timing": timing,
                             "rehearsal_tracking_rms_mm": r.data.get("tracking_rms_mm")})
        # the routine loop runs well-defined tasks from working memory: the plan goes there first
        in_wms = False
        task_arrays = plan_arrays(plan)
        if "q_solved" in r.arrays:  # the rehearsal solved the joint reference: the routine loop reuses it
            task_arrays["q_solved"] = r.arrays["q_solved"].to_numpy()
        try:
            w = self.bb.request(self.bb.key("wms.query"), "put",
                                {"key": "plan", "kind": "planned_trajectory", "priority": 1.0,
                                 "value": {"goal": goal.words, "request_id": task.request_id}},
                                arrays=task_arrays, timeout=5.0)
            in_wms = bool(w.ok)
        except QueryFailed:
            pass
        if not in_wms:
            self.bb.error("wms_unavailable", "working memory did not take the plan: handing it to the routine "
                          "loop directly", request_id=task.request_id)
        try:
            ack = self.bb.request(self.bb.key("routine.query"), "execute",
                                  {"id": self._exec_id(), "q0": state.data["q"], "wms_key": "plan"},
                                  arrays=None if in_wms else task_arrays, timeout=10.0)
        except QueryFailed as exc:
            self._fail(task, "execution_failed", f"the routine loop did not take '{goal.words}': {exc}")
            return
        if not ack.ok:
            self._fail(task, "execution_failed", f"the routine loop refused '{goal.words}': {ack.error}")

    def _execution_done(self, data: dict[str, Any]) -> None:
        task = self.current
        assert task is not None and task.plan is not None
        g = task.goals[task.index]
        skill = self.skills[g["skill"]]
        goal = Goal(g["action"], g["object"], g.get("modifiers", {}), g.get("words", ""))
        res = task.results[-1]
        res.update({k: data.get(k) for k in ("ok", "tracking_rms_mm", "duration_s", "first_setpoint_latency_s",
                                             "reason", "t_sim_from", "t_sim_to")})
        outcome_arrays: dict[str, np.ndarray] = {}
        if data.get("ok"):
            try:
                # the ink this execution left: strokes begun between its first and last control step
                st = self.bb.request(self.bb.key("actuator.query"), "ink",
                                     {"t_from": data.get("t_sim_from"), "t_to": data.get("t_sim_to")}, timeout=10.0)
                strokes = [np.asarray(s, float) for s in st.data["strokes"]]
                reh = Rehearsal(t=np.zeros(0), q=np.zeros((0, 6)), tip=np.zeros((0, 3)), contact=np.zeros(0, bool),
                                ink=strokes, problems=[])
                verdict = skill.assess(goal, task.plan, reh)
                res["assessment"] = verdict.data
                res["recognised_ok"] = verdict.ok
                for i, s in enumerate(strokes):
                    outcome_arrays[f"ink_{i}"] = s
                if np.asarray(task.plan.pen_down).any():  # the page changed: keep a picture of it
                    page = self.cfg.data_path("pages", f"page-{time.strftime('%Y%m%d-%H%M%S')}.png")
                    sv = self.bb.request(self.bb.key("actuator.query"), "page_save", {"path": str(page)},
                                         timeout=10.0)
                    if sv.ok:
                        res["page"] = sv.data["path"]
            except (QueryFailed, KeyError) as exc:
                res["assessment_error"] = str(exc)
        try:
            outcome_arrays.update(plan_arrays(task.plan))
            res["execution"] = self.ltm.put(
                "episodic", "execution", meta={"command": task.command, "goal": g, **json_safe(res)},
                arrays=outcome_arrays, label=g["object"], status="succeeded" if data.get("ok") else "failed",
                skill=skill.name, parent=task.models[0].id if task.models else None)
        except LtmError as exc:
            self.bb.error("outcome_not_stored", str(exc), request_id=task.request_id)
        if not data.get("ok"):
            self._fail(task, "execution_failed", f"'{goal.words}' did not finish: {data.get('reason')}")
            return
        task.index += 1
        self._start_goal()

    # -- queries ------------------------------------------------------------------------------------------
    def op_state(self, args: dict[str, Any], arrays: dict[str, Any]) -> dict[str, Any]:
        return {"current": None if self.current is None else {"command": self.current.command,
                                                             "index": self.current.index},
                "queued": len(self.tasks), "models_learned": self.learned}

    def op_skills(self, args: dict[str, Any], arrays: dict[str, Any]) -> dict[str, Any]:
        return {"skills": [c.describe() for c in self.skill_classes.values()]}

    def op_learn(self, args: dict[str, Any], arrays: dict[str, Any]) -> dict[str, Any]:
        """Learn (again) from a stored episode, e.g. after a skill was installed."""
        return {"models": self.learn(str(args["episode"]))}


def _rehearsal(data: dict[str, Any], a: dict[str, np.ndarray]) -> Rehearsal:
    return Rehearsal(t=a.get("t", np.zeros(0)), q=a.get("q", np.zeros((0, 6))), tip=a.get("tip", np.zeros((0, 3))),
                     contact=a.get("contact", np.zeros(0, bool)),
                     ink=[np.asarray(s, float) for s in data.get("ink", [])], problems=list(data.get("problems", [])))


def _brief(evidence: dict[str, Any]) -> dict[str, Any]:
    return {k: v for k, v in evidence.items() if isinstance(v, (str, int, float, bool)) or k in ("scores",)}
