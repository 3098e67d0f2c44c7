"""Benchmark: faults during work and floods, on a real group (``isac bench chaos``).

Kills: each agent is killed with SIGKILL at a moment of work (a demonstration being dragged, a command being
planned, a movement being written), chosen by a seeded random delay into that moment. For each kill the
bench measures what the person who asked sees: the seconds from the kill to the answer of the task under way
(a teach, a spoken command), whether the arm moved after that answer while nobody asked (it is watched for
``still_s`` once the killed agent is back and the arm has braked: 0.5 s, then as long as the actuator says it
is still braking (its state's ``settling``; at most 5 s)), whether anything is left
stuck (the executive not idle, the routine loop still executing, the actuator still teaching), and at the
end whether every LTM entry that was acknowledged (an ``episode_stored`` or ``model_learned`` event) is
still in the LTM file.

Floods: a spawned process publishes as fast as it can on every key the actuator reads (``cmd/actuator``,
``percept/force``, ``cmd/control/actuator``: garbage, valid-but-useless messages, both) for ``flood_s``
seconds of realtime pacing. Measured: the control rate (the actuator's own step count over the wall clock)
against its nominal rate, the reactive stop of over-limit percepts sent during the flood (control steps
from the percept's arrival to the stop; percepts the flooded inbox refused are counted apart), and the
growth of the actuator's resident memory.

What the bench needs of the installed skills: a teacher (for the teaching moment) and, for the planning and
writing moments, a command whose model that teacher's item gives (``--item``/``--command``; by default the
writing skill's "1" / "write one", else the gesture skill's "wave" / "wave hello").
"""

from __future__ import annotations

import multiprocessing as mp
import os
import queue
import random
import signal
import tempfile
import threading
import time
import uuid
from pathlib import Path
from typing import Any, Callable

import numpy as np

__all__ = ["bench_chaos", "flood_actuator"]

MOMENTS = ("teaching", "planning", "writing")


def _rss_mb(pid: int) -> float:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return float("nan")


def _pick_task(g: Any, item: str | None, command: str | None) -> tuple[str, str, str]:
    teachers = {t["name"]: t for t in g.request("actuator.query", "teachers").data["teachers"]}
    if item and command:
        teacher = next((n for n, t in teachers.items() if item in t["items"]), None)
        if teacher is None:
            raise ValueError(f"no installed teacher teaches {item!r}: the teachers know "
                             f"{ {n: sorted(t['items'])[:12] for n, t in teachers.items()} }")
        return teacher, item, command
    for name in sorted(teachers):  # the installed teachers' own examples, by name: the same task every run
        ex = teachers[name].get("example")
        if ex and ex[0] in teachers[name]["items"]:
            return name, str(ex[0]), str(ex[1])
    raise ValueError("the chaos bench needs a skill whose teacher gives an example task (the writing or the "
                     "gesture skill), or --item and --command")


def _teach(cfg: Any, teacher: str, item: str, out: dict[str, Any]) -> None:
    from ..blackboard import Blackboard
    from ..cli.arm import teach

    try:
        with Blackboard.connect(cfg, source="chaos-teacher") as bb:
            out["result"] = teach(bb, item, teacher=teacher, timeout=120.0)
    except Exception as exc:  # the answer may be a refusal: that is an answer too
        out["error"] = f"{type(exc).__name__}: {exc}"
    out["t_answer"] = time.monotonic()


class _Watch:
    """What the bench hears: events and errors, and the arm's joint angles."""

    def __init__(self, g: Any):
        self.g = g
        self.events = g.listen("event/**")
        self.errors = g.listen("error/**")
        self.joints = g.listen("sensor/joint_state")
        self.acked: set[str] = set()

    def drain_acks(self) -> None:
        while True:
            try:
                m = self.events.get_nowait()
            except queue.Empty:
                return
            self._ack(m)

    def _ack(self, m: Any) -> None:
        p = getattr(m, "payload", None)
        if getattr(p, "name", None) == "episode_stored" and p.data.get("id"):
            self.acked.add(str(p.data["id"]))
        if getattr(p, "name", None) == "model_learned" and p.data.get("model"):
            self.acked.add(str(p.data["model"]))

    def wait_event(self, pred: Callable[[Any], bool], timeout: float) -> Any:
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                m = self.events.get(timeout=min(left, 0.5))
            except queue.Empty:
                continue
            self._ack(m)
            if pred(m):
                return m

    def motion_rad(self, seconds: float) -> float:
        """How far any joint moved during ``seconds`` (from the first sample heard)."""
        while True:
            try:
                self.joints.get_nowait()
            except queue.Empty:
                break
        qs = []
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            try:
                qs.append(self.joints.get(timeout=0.2).payload.q)
            except queue.Empty:
                continue
        if len(qs) < 2:
            return float("nan")
        q = np.asarray(qs, float)
        return float(np.abs(q - q[0]).max())


def _alive_again(g: Any, name: str, old_pid: int | None, timeout: float = 60.0) -> bool:
    def back() -> bool:
        a = g.agent(name)
        return bool(a["alive"] and a["pid"] and a["pid"] != old_pid)

    try:
        g.wait_until(back, timeout, f"{name} restarted")
    except TimeoutError:
        return False
    return True


def _braking(g: Any, bound_s: float = 5.0) -> float:
    """Wait while the arm brakes from a movement cut short (fast pacing simulates its braking, at most
    settle_max_s of simulation, as fast as the machine lets it: on a loaded one, more than the half second
    waited before): seconds waited, at most ``bound_s`` (an arm still driven is then measured as it moves)."""
    t0 = time.monotonic()
    while time.monotonic() - t0 < bound_s:
        try:
            if not g.request("actuator.query", "state", timeout=2.0).data.get("settling"):
                break
        except Exception:
            pass
        time.sleep(0.05)
    return time.monotonic() - t0


def _stuck(g: Any) -> list[str]:
    out = []
    for name, op, bad in (("executive.query", "state", lambda d: d.get("state") != "idle" or d.get("queued")),
                          ("routine.query", "state", lambda d: d.get("executing") is not None),
                          ("actuator.query", "state", lambda d: d.get("teaching") is not None)):
        deadline = time.monotonic() + 15.0  # a task answered may still be finishing its last request
        while True:
            try:
                d = g.request(name, op, timeout=3.0).data
                if not bad(d):
                    break
                why = f"{name.split('.')[0]}: {d}"
            except Exception as exc:
                why = f"{name.split('.')[0]}: no answer ({exc})"
            if time.monotonic() > deadline:
                out.append(why[:200])
                break
            time.sleep(0.3)
    return out


def _scenario(g: Any, w: _Watch, agent: str, moment: str, task: tuple[str, str, str], rng: random.Random,
              still_s: float) -> dict[str, Any]:
    from ..messages import Control, TextCommand

    teacher, item, command = task
    g.inject(g.key("cmd.control", agent="actuator"), Control(command="reset"))
    rid = "chaos-" + uuid.uuid4().hex[:8]
    res: dict[str, Any] = {"agent": agent, "moment": moment}
    pid = g.agent(agent)["pid"]
    t_kill = None
    if moment == "teaching":
        out: dict[str, Any] = {}
        th = threading.Thread(target=_teach, args=(g.cfg, teacher, item, out), daemon=True)
        th.start()
        if w.wait_event(lambda m: m.payload.name == "teach_started", 60) is None:
            return {**res, "error": "the demonstration never started"}
        time.sleep(rng.uniform(0.0, 0.2))  # fast pacing: a demonstration lasts about a second of wall time
        t_kill = time.monotonic()
        os.kill(pid, signal.SIGKILL)
        th.join(120)
        answered = "t_answer" in out
        res["killed_after_answer"] = answered and out["t_answer"] < t_kill
        res.update(answer=("ok" if "result" in out else out.get("error", "")[:200]),
                   answer_s=(out["t_answer"] - t_kill) if answered else None)
    else:
        g.inject("percept/text", TextCommand(text=command, request_id=rid))
        if moment == "planning":
            if w.wait_event(lambda m: m.payload.name == "goal" and m.payload.request_id == rid, 30) is None:
                return {**res, "error": "no goal for the command"}
            time.sleep(rng.uniform(0.0, 0.3))
        else:  # writing: the routine loop tracks the plan
            deadline = time.monotonic() + 60
            while time.monotonic() < deadline:
                try:
                    if g.request("routine.query", "state", timeout=2.0).data.get("executing"):
                        break
                except Exception:
                    pass
                time.sleep(0.05)
            else:
                return {**res, "error": "the command never reached the routine loop"}
            time.sleep(rng.uniform(0.1, 0.6))
        t_kill = time.monotonic()
        os.kill(pid, signal.SIGKILL)
        m = w.wait_event(lambda m: m.payload.name == "response" and m.payload.request_id == rid, 120)
        res.update(answer=None if m is None else ("ok" if m.payload.data.get("ok") else
                                                  str(m.payload.data.get("text", ""))[:200]),
                   answer_s=None if m is None else time.monotonic() - t_kill)
    res["restarted"] = _alive_again(g, agent, pid)
    time.sleep(0.5)  # the arm's own braking from a movement cut short is not a motion of its own
    res["braking_s"] = _braking(g)
    res["moved_after_answer_rad"] = w.motion_rad(still_s)
    res["stuck"] = _stuck(g)
    w.drain_acks()
    return res


def _flood_proc(cfg_json: str, keys: list[str], seconds: float, ready: Any, go: Any, counts: Any,
                q_hold: list[float]) -> None:
    from ..blackboard import open_session
    from ..config import Config
    from ..messages import Control, ForceState, Setpoint, encode_payload

    cfg = Config.model_validate_json(cfg_json)
    s = open_session(cfg, role="client")  # an insider's login: the router would refuse an outsider's flood
    pubs = [s.declare_publisher(k) for k in keys]
    valid = {
        # valid but useless: the pose the arm holds (a flood that drove the arm would stop it on contact)
        "cmd/actuator": encode_payload(Setpoint(q=q_hold), source="flood", robot=cfg.robot, seq=0),
        "percept/force": encode_payload(ForceState(force=[0.0] * 3, torque=[0.0] * 3, contact=False, t_sim=0.0),
                                        source="flood", robot=cfg.robot, seq=0),
        "cmd/control": encode_payload(Control(command="nothing-known"), source="flood", robot=cfg.robot, seq=0),
    }
    msgs = []
    for k in keys:
        v = next((b for name, b in valid.items() if f"/{name}" in k), b"{}")
        msgs.append([b"\x00garbage" * 4, b'{"kind": "setpoint", "v": 1}', v, b"not json at all"])
    ready.set()
    go.wait(30)
    n = 0
    t_end = time.monotonic() + seconds
    while time.monotonic() < t_end:
        for _ in range(200):
            for p, m in zip(pubs, msgs):
                p.put(m[n & 3])
            n += 1
    counts.value = n * len(pubs)
    for p in pubs:
        p.undeclare()
    s.close()


def flood_actuator(g: Any, seconds: float, *, percepts_every_s: float = 1.0,
                   keys: list[str] | None = None) -> dict[str, Any]:
    """Flood every key the actuator reads (or ``keys``) for ``seconds`` and measure its control rate, reactive
    stops and memory during it (``g``: a running group in realtime pacing)."""
    from ..messages import Control, ForceState

    st = g.request("actuator.query", "state").data
    hz = float(st["control_hz"])
    pid = g.agent("actuator")["pid"]
    keys = keys or [g.key("cmd.actuator"), g.key("percept.force"), g.key("cmd.control", agent="actuator")]
    ctx = mp.get_context("spawn")
    ready, go, counts = ctx.Event(), ctx.Event(), ctx.Value("q", 0)
    from ..credential import GROUP_USER, as_user

    proc = ctx.Process(target=_flood_proc, args=(as_user(g.cfg, GROUP_USER).model_dump_json(), keys, seconds,
                                                 ready, go, counts, list(st["q"])), daemon=True)
    proc.start()
    ready.wait(60)
    estops = g.listen("event/estop")
    rss0 = _rss_mb(pid)
    # the steps from now: the flooder's start-up (seconds on a busy machine) is no part of the window
    s0, w0 = g.request("actuator.query", "state").data["steps"], time.monotonic()
    go.set()
    stops, sent, lat = [], 0, []
    t_end = w0 + seconds
    worst_rss = rss0
    while time.monotonic() < t_end - 0.5:
        time.sleep(percepts_every_s)
        # reset by query: the control key is flooded too, and a reset lost in the flood is no stop measured
        g.request("actuator.query", "reset", timeout=10.0)
        g.inject("percept/force", ForceState(force=[0, 0, 0], torque=[0, 0, 0], contact=True, contact_force=30.0,
                                             t_sim=0.0))
        sent += 1
        try:
            e = g.wait_for(lambda m: m.payload.name == "estop", 2.0, inbox=estops).payload.data
            if e.get("steps_since_percept") is not None:
                stops.append(int(e["steps_since_percept"]))
            if e.get("latency_s") is not None:  # end to end: the percept's stamp to the stop, transport included
                lat.append(float(e["latency_s"]) * 1e3)
        except TimeoutError:
            pass
        worst_rss = max(worst_rss, _rss_mb(pid))
    st1 = g.request("actuator.query", "state", timeout=10.0).data
    s1, w1 = st1["steps"], time.monotonic()
    proc.join(seconds + 30)
    g.inject(g.key("cmd.control", agent="actuator"), Control(command="reset"))
    rate = (s1 - s0) / (w1 - w0)
    return {"keys": keys, "seconds": seconds, "messages_sent": int(counts.value), "control_hz": hz,
            "control_rate_hz": rate,
            "control_rate_share": rate / hz, "percepts_sent": sent, "stops": len(stops),
            "stop_steps_p99": float(np.percentile(stops, 99)) if stops else None,
            "stop_steps_max": max(stops) if stops else None,
            "stop_latency_ms_p99": float(np.percentile(lat, 99)) if lat else None,
            "rss_mb_before": rss0, "rss_mb_worst": worst_rss, "rss_growth_mb": worst_rss - rss0}


def outsider(g: Any, seconds: float = 2.0) -> dict[str, Any]:
    """A raw Zenoh client without the group's credential: what it reads, changes and gets answered."""
    import zenoh

    from ..blackboard import zenoh_config
    from ..messages import Request, Setpoint, TextCommand, encode_payload

    out: dict[str, Any] = {"connected": False, "samples_read": 0, "answers": 0, "arm_moved_rad": None}
    try:
        s = zenoh.open(zenoh_config(g.cfg.zenoh, role="client"))
    except Exception as exc:  # refused at the door: the best outcome
        out["refused"] = str(exc).splitlines()[0][:120]
        return out
    out["connected"] = True
    got: list[int] = []
    sub = s.declare_subscriber(f"isac/{g.cfg.robot}/**", lambda smp: got.append(1))
    q0 = np.asarray(g.request("actuator.query", "state").data["q"])
    for _ in range(50):
        s.put(g.key("cmd.actuator"), encode_payload(Setpoint(q=(q0 + 0.3).tolist()), source="actuator",
                                                    robot=g.cfg.robot, seq=0))
        s.put(g.key("percept.text"), encode_payload(TextCommand(text="write one"), source="text",
                                                    robot=g.cfg.robot, seq=0))
    req = encode_payload(Request(op="state"), source="x", robot=g.cfg.robot, seq=0)
    for name in ("actuator.query", "ltm.query", "group.query", "executive.query"):
        out["answers"] += sum(1 for r in s.get(g.key(name), payload=req, timeout=1.0) if r.ok is not None)
    time.sleep(seconds)
    sub.undeclare()
    s.close()
    out["samples_read"] = len(got)
    out["arm_moved_rad"] = float(np.abs(np.asarray(g.request("actuator.query", "state").data["q"]) - q0).max())
    return out


def hostile(g: Any) -> dict[str, Any]:
    """Valid-looking hostile input from an insider's login (coercions, NaN, signed and zero sizes, forged
    sources): how far the arm moved because of it (goal: not at all)."""
    import json

    from ..credential import GROUP_USER, as_user
    from ..blackboard import open_session

    q0 = np.asarray(g.request("actuator.query", "state").data["q"])
    robot = g.cfg.robot
    cases = {
        "bool joints": {"q": [True] * 6},
        "string joints": {"q": ["0.3"] * 6},
        "NaN joint": {"q": [float("nan")] + [0.0] * 5},
        "huge joint": {"q": [1e999] * 6},
        "five joints": {"q": [0.3] * 5},
        "extra field": {"q": (q0 + 0.3).tolist(), "gain": 100},
    }
    s = open_session(as_user(g.cfg, GROUP_USER), role="client")
    for payload in cases.values():
        env = {"kind": "setpoint", "v": 1, "source": "routine", "robot": robot, "t": time.time(), "seq": 0,
               "payload": payload}
        s.put(g.key("cmd.actuator"), json.dumps(env, allow_nan=True).encode())
    commands = ["write -1", "write one 0 mm tall", "write one -40 mm tall", "write +1"]
    answers = {}
    for text in commands:
        r = g.cli("say", text, "--json", "--timeout", "60", check=False)
        answers[text] = r.returncode
    time.sleep(0.5)
    s.close()
    moved = float(np.abs(np.asarray(g.request("actuator.query", "state").data["q"]) - q0).max())
    return {"setpoint_cases": sorted(cases), "commands": answers, "arm_moved_rad": moved}


def bench_chaos(*, agents: list[str] | None = None, moments: tuple[str, ...] = MOMENTS, seed: int = 7,
                flood_s: float = 20.0, floods: int = 5, still_s: float = 2.0, item: str | None = None,
                command: str | None = None,
                pairs: list[tuple[str, str]] | None = None,
                progress: Callable[[str], None] | None = None) -> dict[str, Any]:
    """Every agent (or ``agents``) killed at every moment (or ``moments``), or just the ``(agent, moment)``
    ``pairs``; then the outsider, the hostile input and ``floods`` floods of ``flood_s`` each (0: none) on one
    group, one after the other (``flood``: the one of the lowest control rate, ``floods``: each)."""
    from ..cli.arm import teach
    from ..testing import running_group

    say = progress or (lambda s: None)
    rng = random.Random(seed)
    out: dict[str, Any] = {"seed": seed, "kills": []}
    with tempfile.TemporaryDirectory() as d:
        with running_group(Path(d) / "kills", overrides={"agents.actuator.params.pacing": "fast"}) as g:
            names = [a["name"] for a in g.ps()["agents"]]
            unknown = sorted((set(agents or ()) | {a for a, _ in pairs or ()}) - set(names))
            if unknown:
                raise ValueError(f"no agent {', '.join(unknown)} in the group: it has {', '.join(names)}")
            todo = [a for a in names if agents is None or a in agents]
            task = _pick_task(g, item, command)
            out["task"] = {"teacher": task[0], "item": task[1], "command": task[2]}
            w = _Watch(g)
            say(f"teaching {task[1]!r} so that {task[2]!r} has a model")
            first = teach(g.bb, task[1], teacher=task[0], timeout=120.0)
            if first.get("result") != "model_learned":
                raise RuntimeError(f"the chaos bench's first demonstration was not learned: {first}")
            w.drain_acks()
            w.acked.update({first["episode"], first["model"]})
            for agent, moment in pairs or [(a, m) for a in todo for m in moments]:
                say(f"kill -9 {agent} while {moment}")
                r = _scenario(g, w, agent, moment, task, rng, still_s)
                say(f"  -> answered in {r.get('answer_s')} s: {r.get('answer')}; stuck {r.get('stuck')}")
                out["kills"].append(r)
            entries = _ltm_ids(g)
            out["acknowledged_entries"] = len(w.acked)
            out["lost_entries"] = sorted(w.acked - entries)
            # with a model of the command learned, so that a command obeyed would move the arm
            say("a client without the credential")
            out["outsider"] = outsider(g)
            say("hostile input from an insider's login")
            out["hostile"] = hostile(g)
        if flood_s > 0 and floods > 0:
            with running_group(Path(d) / "flood", agents=["actuator", "routine"]) as g:
                out["floods"] = []
                for i in range(floods):
                    say(f"flooding the actuator's keys for {flood_s:g} s ({i + 1} of {floods})")
                    out["floods"].append(flood_actuator(g, flood_s))
                    say(f"  -> control rate {out['floods'][-1]['control_rate_share']:.1%} of nominal")
                out["flood"] = min(out["floods"], key=lambda f: f["control_rate_share"])
    return out


def _ltm_ids(g: Any) -> set[str]:
    from ..memory.client import LtmClient

    return {e["id"] for e in LtmClient(g.bb).list(limit=100_000)}
