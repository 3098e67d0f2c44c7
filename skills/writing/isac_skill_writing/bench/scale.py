"""``isac bench scale``: what the work costs as it grows (issue #26).

Three parts, each through real running groups (``isac up``: Zenoh router, SQLite, MuJoCo):

* **memory** - long-term memory holding 10, 100, 1,000, 10,000 behaviour models (``sizes``). The models are
  made from real digits: ``n_real`` of them (the shared UNIPEN file, :func:`~isac_handwriting.strokes.
  shared_data_file`: ``$ISAC_UNIPEN`` or ``../shared/data`` beside the repository; else the shipped subset),
  stratified by label, each taught through the simulated arm and learned by :class:`WritingSkill` in this
  process, as ``isac bench labelling`` does, and stored as the central executive stores what it learned
  (its arrays, its figures as ``png_`` arrays, its meta). Learning 10,000 from scratch would take the
  better part of an hour (one learning is timed: ``learn_ms``), so the ``n_real`` models are stored again
  and again, round-robin, until memory holds ``size`` of them: each copy is its own set of records, as a
  person who taught that much would have left, put *through the group's LTM agent*: its demonstration
  (episodic, with the real demonstration's arrays), its behaviour model (procedural, ``parent`` its own
  demonstration, its own id, the real model's label and arrays; ``meta.scale_copy_of`` names the real
  model it copies) and its label (semantic). Measured at each size: the store of one model (p50 of the last
  puts), ``isac memory ls`` (the command, start to end, and the LTM agent's listing of every behaviour model
  alone), the retrieval a command does (``write six``: the executive's lookup of the newest labelled model of
  the label, then the model without its pictures), labelling a demonstration (a real demonstration put in
  episodic memory, then ``executive.query learn``: fetch it, learn and label it, store the model and its
  label, the whole of what the executive does when ``episode_stored`` comes), opening the file as the LTM agent
  does when it starts (its check at open) and with the whole file checked, and the PSS of the LTM and executive
  agents (one figure when the config runs them in one process).
* **commands** - command -> first setpoint for 1, 5 and 20 digits. The language has no numerals of several
  digits (an object is one digit, a number word, or "ten"), so a command of *n* digits is ``write 1 2 3 ...``
  (*n* objects of one action, written side by side); the page is cleared before each command, and the
  group's first command (``write 1``, which loads the skills) is reported apart. At the default size a page
  holds two lines of 9 digits: a command of 20 is refused at its 19th digit, after the first 18 are written
  (the first setpoint comes long before).
* **robots** - 1, 2 and 4 robots on one machine, each its own group (own robot name, data dir, port). The
  idle CPU of each group (every process of it, from ``/proc``) with all of them waiting; then one of them
  writes and each group's control rate is measured as ``isac bench chaos`` measures it (the actuator's
  control steps over wall-clock time, realtime pacing).

The goals (:data:`GOALS`) are judged by the rows of :mod:`~isac_skill_writing.bench.specs`.
"""

from __future__ import annotations

import contextlib
import os
import queue
import tempfile
import time
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

__all__ = ["GOALS", "bench_scale", "bench_memory", "bench_commands", "bench_robots", "command_for", "judge",
           "make_models", "rows", "run"]

#: the goals of issue 26 this bench judges
GOALS: dict[str, tuple[str, float]] = {
    "retrieval_ratio": ("<=", 2.0),           # retrieval p50 at the largest size / at the smallest
    "labelling_ratio": ("<=", 2.0),           # labelling p50 at the largest size / at the smallest
    "first_setpoint_ms_longest": ("<=", 250.0),  # command -> first setpoint p50, the longest command
    "control_rate_share_most_robots": (">=", 0.99),  # the writing robot's control rate / nominal, most robots
}

PNG_PREFIX = "png_"  # as the central executive names a model's figures (isac_arch.agents.executive)
SKILL = "writing"


class RealModel(NamedTuple):
    """One digit taught through the arm and learned: what the executive would store for it."""

    id: str  # the digit's record id
    label: str  # the taught label (a person corrects a misread one: the model is stored with it)
    learned_label: str | None
    meta: dict[str, Any]
    arrays: dict[str, np.ndarray]
    episode: dict[str, np.ndarray]  # the demonstration: theta, contact, force
    learn_ms: float


def _pct(v: list[float], q: float = 50) -> float:
    return float(np.percentile(v, q)) if v else float("nan")


def _pss_mb(pid: int | None) -> float:
    try:
        for line in Path(f"/proc/{pid}/smaps_rollup").read_text().splitlines():
            if line.startswith("Pss:"):
                return int(line.split()[1]) / 1024.0
    except (OSError, TypeError):
        pass
    return float("nan")


def _cpu_s(pid: int) -> float:
    try:
        s = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return float("nan")
    f = s[s.rindex(")") + 2:].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def make_models(data: str | Path | None = None, *, n: int = 200, seed: int = 0, body: Any = None,
                progress: bool = False) -> tuple[list[RealModel], dict[str, Any]]:
    """``n`` real behaviour models: digits (stratified by label) taught through the simulated arm of ``body`` and
    learned by the writing skill, in this process, stored-ready as the executive stores them."""
    from isac_arch.body.physics import BodyPhysics
    from isac_arch.messages import json_safe
    from isac_arch.skills import Episode
    from isac_handwriting.bench import progress_bar
    from isac_handwriting.strokes import load_characters, shared_data_file, stratified, teacher_path
    from isac_handwriting.teaching import UnreachablePathError, reach_centre_mm, teach
    from isac_skill_writing.skill import WritingSkill

    path = Path(data) if data is not None else shared_data_file()
    ph = BodyPhysics.of(body)
    skill = WritingSkill({"use_tesseract": False}, body=ph.spec)
    at = reach_centre_mm(ph.spec)
    sample = stratified(load_characters(path), n, seed)
    out: list[RealModel] = []
    failed = 0
    with progress_bar("teach and learn the real models", len(sample), progress) as advance:
        for d in sample:
            ph.reset()
            try:
                ep = teach(ph, teacher_path(d, at=at))
            except UnreachablePathError:
                failed += 1
                advance()
                continue
            arrays = {"theta": ep.theta(), "contact": ep.contact, "force": ep.force}
            t0 = time.perf_counter()
            try:
                L = skill.learn(Episode(id=d.id, kind="demonstration", meta={}, arrays=arrays))
            except Exception:  # a demonstration the skill cannot learn is skipped (counted)
                failed += 1
                advance()
                continue
            dt = time.perf_counter() - t0
            model_arrays = dict(L.arrays)
            for name, png in L.figures.items():
                model_arrays[PNG_PREFIX + name] = np.frombuffer(png, dtype=np.uint8)
            meta = json_safe({**L.meta, "confidence": L.confidence, "evidence": L.evidence, "learning_s": dt})
            out.append(RealModel(d.id, d.label, L.label, meta, model_arrays, arrays, dt * 1e3))
            advance()
    if not out:
        raise RuntimeError(f"no model could be made from {path or 'the shipped digits'}")
    learn = [m.learn_ms for m in out]
    info = {"data": str(path) if path else "the shipped subset", "n_real": len(out), "failed": failed,
            "learn_ms_p50": _pct(learn), "learn_ms_max": max(learn),
            "model_bytes_mean": float(np.mean([sum(a.nbytes for a in m.arrays.values()) for m in out])),
            "learned_as_taught": sum(m.learned_label == m.label for m in out) / len(out)}
    return out, info


# ----------------------------------------------------------------------------------------------- memory
class _Filler:
    """Stores copies of the real models through the LTM agent, as a person who taught them would leave them."""

    def __init__(self, ltm: Any, models: list[RealModel]):
        self.ltm, self.models = ltm, models
        self.n = 0  # behaviour models stored
        self.put_ms: list[float] = []  # the behaviour model's own put, each

    def store(self, m: RealModel, tag: str) -> tuple[str, str]:
        ep = self.ltm.put("episodic", "demonstration", meta={"sample_hz": 100.0, "n_samples": len(m.episode["theta"]),
                                                             "teacher": "scale", "item": m.label, "scale": tag},
                          arrays=m.episode, label=m.label, status="labelled", skill=SKILL)
        t0 = time.perf_counter()
        mid = self.ltm.put("procedural", "behaviour_model", meta={**m.meta, "episode": ep, "scale_copy_of": m.id},
                           arrays=m.arrays, label=m.label, status="labelled", skill=SKILL, parent=ep)
        self.put_ms.append((time.perf_counter() - t0) * 1e3)
        self.ltm.put("semantic", "label", meta={"model": mid, "confidence": m.meta.get("confidence"), "skill": SKILL},
                     label=m.label, skill=SKILL, parent=mid)
        self.n += 1
        return ep, mid

    def fill_to(self, size: int, advance: Any = None) -> None:
        while self.n < size:
            self.store(self.models[self.n % len(self.models)], "copy")
            if advance is not None:
                advance()


def _retrieve(ltm: Any, label: str) -> tuple[float, float]:
    """What the executive does to find a command's model (``_find_model``, then ``_stored_models``): ms of each."""
    t0 = time.perf_counter()
    found = ltm.list(memory="procedural", kind="behaviour_model", skill=SKILL, label=label, status="labelled",
                     newest_first=True, limit=1)
    t1 = time.perf_counter()
    if not found:
        raise RuntimeError(f"no labelled model for {label!r} in memory")
    ltm.get(found[0]["id"], skip_prefix=PNG_PREFIX)
    return (t1 - t0) * 1e3, (time.perf_counter() - t1) * 1e3


def _learn_once(g: Any, ltm: Any, m: RealModel) -> tuple[float, int, str | None]:
    """A real demonstration put in episodic memory, then learned and labelled by the executive (``learn``: what
    ``episode_stored`` sets off); ms of the learning, models made, the error if none was."""
    ep = ltm.put("episodic", "demonstration", meta={"sample_hz": 100.0, "teacher": "scale",
                                                    "n_samples": len(m.episode["theta"])},
                 arrays=m.episode, status="unlabelled", skill=SKILL)
    t0 = time.perf_counter()
    r = g.request("executive.query", "learn", {"episode": ep}, timeout=120.0)
    ms = (time.perf_counter() - t0) * 1e3
    made = len(r.data.get("models", [])) if r.ok and isinstance(r.data, dict) else 0
    return ms, made, None if made else (r.error or "no model")


def bench_memory(models: list[RealModel], sizes: tuple[int, ...], *, reps: int = 20, label_reps: int = 5,
                 ls: bool = True, progress: bool = False) -> dict[str, Any]:
    """Memory of each of ``sizes`` behaviour models (ascending, filled on the way) in one running group."""
    from isac_arch.memory.client import LtmClient
    from isac_arch.memory.ltm import LtmStore, open_check
    from isac_arch.testing import running_group
    from isac_handwriting.bench import progress_bar

    sizes = tuple(sorted(sizes))
    out: dict[str, Any] = {}
    labels = sorted({m.label for m in models})
    with tempfile.TemporaryDirectory(prefix="isac-scale-") as tmp, running_group(
            Path(tmp), agents=["ltm", "executive"]) as g:
        ltm = LtmClient(g.bb, timeout=120.0)
        fill = _Filler(ltm, models)
        # the executive's first learning loads what it learns with: not measured (its model counts in memory)
        fill.n += _learn_once(g, ltm, models[0])[1]
        with progress_bar("fill long-term memory", sizes[-1], progress) as advance:
            for size in sizes:
                fill_t0 = time.perf_counter()
                fill.fill_to(size, advance)
                row: dict[str, Any] = {"models": fill.n, "fill_s": time.perf_counter() - fill_t0,
                                       "store_ms_p50": _pct(fill.put_ms[-100:]),
                                       "store_ms_p90": _pct(fill.put_ms[-100:], 90)}
                lst, get = [], []
                for k in range(reps):
                    a, b = _retrieve(ltm, labels[k % len(labels)])
                    lst.append(a)
                    get.append(b)
                tot = [a + b for a, b in zip(lst, get)]
                row.update(retrieval_ms_p50=_pct(tot), retrieval_ms_p90=_pct(tot, 90), lookup_ms_p50=_pct(lst),
                           model_get_ms_p50=_pct(get))
                t0 = time.perf_counter()
                every = ltm.list(memory="procedural", kind="behaviour_model")
                row["agent_list_ms"] = (time.perf_counter() - t0) * 1e3
                row["agent_list_entries"] = len(every)
                if ls:
                    t0 = time.perf_counter()
                    r = g.cli("memory", "ls", timeout=600.0, check=False)
                    row["memory_ls_s"] = time.perf_counter() - t0
                    row["memory_ls_exit"] = r.returncode
                    if r.returncode:
                        row["memory_ls_error"] = (r.stderr or r.stdout).strip().splitlines()[-1:] or ["?"]
                # what opening the file costs (its check at open, PRAGMA quick_check), as the LTM agent pays it when
                # it (re)starts and the CLI when no group runs: the same check (open_check), and the whole file's
                path = Path(tmp, "isac-data", "ltm.sqlite")
                for key, check in (("open_s", open_check(path)), ("open_full_check_s", True)):
                    t0 = time.perf_counter()
                    LtmStore(path, readonly=True, check=check).close()
                    row[key] = time.perf_counter() - t0
                # labelling a demonstration with this many models in memory: what episode_stored sets off
                lab = []
                for k in range(label_reps):
                    ms, made, error = _learn_once(g, ltm, models[k % len(models)])
                    lab.append(ms)
                    if error:
                        row.setdefault("labelling_errors", []).append(error)
                    fill.n += made
                row.update(labelling_ms_p50=_pct(lab), labelling_ms_max=max(lab) if lab else float("nan"))
                row["entries"] = ltm.bb.request(ltm.bb.key("ltm.query"), "count", {}, timeout=60.0).data["count"]
                row["ltm_file_mb"] = sum(p.stat().st_size for p in Path(tmp, "isac-data").glob("ltm.sqlite*")) / 2**20
                pids = {a: g.agent(a)["pid"] for a in ("ltm", "executive")}
                row["pss_mb"] = {a: _pss_mb(p) for a, p in pids.items()}
                row["shared_process"] = pids["ltm"] == pids["executive"]  # agents.NAME.process: one PSS for both
                out[str(size)] = row
    return out


# --------------------------------------------------------------------------------------------- commands
def _store_alphabet(g: Any, models: list[RealModel]) -> None:
    """One real model per digit into the group's LTM, through its LTM agent."""
    from isac_arch.memory.client import LtmClient

    fill = _Filler(LtmClient(g.bb, timeout=60.0), models)
    for label in sorted({m.label for m in models}):
        fill.store(next(m for m in models if m.label == label), "alphabet")


def command_for(n: int) -> str:
    """A command of ``n`` digits: ``write 1 2 3 ...`` (the language takes one digit per object)."""
    return "write " + " ".join("1234567890"[k % 10] for k in range(n))


def _first_setpoint(g: Any, text: str, *, wait_done: bool, timeout: float = 300.0) -> dict[str, Any]:
    """Say ``text``; seconds to the first setpoint on ``cmd/actuator``; with ``wait_done`` the response too."""
    from .writing import timed_command

    sp = g.listen("cmd/actuator")
    ev = g.listen("event/**")
    for q in (sp, ev):
        while not q.empty():
            q.get_nowait()
    rid, first, resp = timed_command(g, sp, ev, text, timeout=timeout, wait_done=wait_done)
    out: dict[str, Any] = {"first_setpoint_ms": None if first is None else first * 1e3}
    if resp is not None:
        out["ok"] = bool(resp.get("ok"))
        out["text"] = str(resp.get("text"))[:200]
        t = (resp.get("results") or [{}])[0].get("timing") or {}
        out["stages_ms"] = {k.removesuffix("_s"): 1e3 * float(v) for k, v in t.items()}
    return {**out, "request_id": rid}


def _wait_response(g: Any, rid: str, timeout: float = 600.0) -> dict[str, Any] | None:
    ev = g.listen("event/**")
    deadline = time.time() + timeout
    while time.time() < deadline:
        try:
            m = ev.get(timeout=0.2)
        except queue.Empty:
            continue
        if getattr(m.payload, "request_id", None) == rid and getattr(m.payload, "name", None) == "response":
            return m.payload.data
    return None


def _page(g: Any, op: str) -> None:
    r = g.request("actuator.query", "observe", {"observer": "page", "op": op, "args": {}})
    if not r.ok:
        raise RuntimeError(f"page {op}: {r.error}")


def bench_commands(models: list[RealModel], lengths: tuple[int, ...], *, reps: int = 3,
                   pacing: str = "fast") -> dict[str, Any]:
    """Command -> first setpoint for commands of each of ``lengths`` digits, in one group (``pacing``, as
    ``isac bench writing``)."""
    from isac_arch.testing import running_group

    out: dict[str, Any] = {"pacing": pacing}
    with tempfile.TemporaryDirectory(prefix="isac-scale-") as tmp, running_group(
            Path(tmp), overrides={"agents.actuator.params.pacing": pacing}) as g:
        _store_alphabet(g, models)
        _page(g, "clear")
        warm = _first_setpoint(g, command_for(1), wait_done=True)  # the first command loads the planner: not measured
        out["warm_up"] = {"first_setpoint_ms": warm["first_setpoint_ms"], "ok": warm.get("ok")}
        for n in lengths:
            text = command_for(n)
            runs = []
            for _ in range(reps):
                _page(g, "clear")
                r = _first_setpoint(g, text, wait_done=True)
                runs.append(r)
            lat = [r["first_setpoint_ms"] for r in runs if r["first_setpoint_ms"] is not None]
            out[str(n)] = {"command": text, "runs": runs, "first_setpoint_ms_p50": _pct(lat),
                           "first_setpoint_ms_max": max(lat) if lat else float("nan"),
                           "answered_ok": sum(bool(r.get("ok")) for r in runs), "reps": reps,
                           # why a command was not written whole (a line of the page holds so many digits)
                           "failures": list(dict.fromkeys(r.get("text", "no response") for r in runs
                                                          if not r.get("ok")))}
    return out


# ----------------------------------------------------------------------------------------------- robots
def _group_pids(g: Any) -> list[int]:
    """The supervisor's and every agent's process, each once (agents may share a process)."""
    return sorted({g.proc.pid} | {int(a["pid"]) for a in g.ps()["agents"] if a.get("pid")})


def _control_rate(g: Any, t0: float, steps0: int) -> dict[str, float]:
    """The actuator's control steps since ``(t0, steps0)`` over the wall clock, as ``isac bench chaos`` measures
    the control rate (:func:`isac_arch.bench.chaos.flood_actuator`)."""
    st = g.request("actuator.query", "state", timeout=10.0).data
    rate = (st["steps"] - steps0) / (time.monotonic() - t0)
    return {"control_rate_hz": rate}


def bench_robots(models: list[RealModel], counts: tuple[int, ...], *, idle_s: float = 10.0, rate_s: float = 5.0,
                 settle_s: float = 5.0, write: int = 10) -> dict[str, Any]:
    """For each of ``counts`` robots, that many groups at once (own robot name, data dir, port): their idle CPU,
    then each one's control rate while the first writes ``write`` digits (realtime pacing)."""
    from isac_arch.testing import running_group

    out: dict[str, Any] = {}
    for n in counts:
        with tempfile.TemporaryDirectory(prefix="isac-scale-") as tmp, contextlib.ExitStack() as stack:
            groups = []
            for i in range(n):
                tag = f"scale{os.getpid() % 10000}r{i}"
                groups.append(stack.enter_context(running_group(
                    Path(tmp) / tag, overrides={"robot": tag, "agents.actuator.params.pacing": "realtime"})))
            _store_alphabet(groups[0], models)
            time.sleep(settle_s)  # the groups come up, then wait: the idle figure is of groups that rest
            pids = [_group_pids(g) for g in groups]
            c0 = [sum(_cpu_s(p) for p in ps) for ps in pids]
            w0 = time.monotonic()
            time.sleep(idle_s)
            dt = time.monotonic() - w0
            idle = [100.0 * (sum(_cpu_s(p) for p in ps) - c) / dt for ps, c in zip(pids, c0)]
            pss = [sum(_pss_mb(p) for p in ps) for ps in pids]
            _page(groups[0], "clear")
            r = _first_setpoint(groups[0], command_for(write), wait_done=False)
            starts = []
            for g in groups:
                st = g.request("actuator.query", "state", timeout=10.0).data
                starts.append((time.monotonic(), int(st["steps"]), float(st["control_hz"])))
            time.sleep(rate_s)
            rates = []
            for g, (t0, s0, hz) in zip(groups, starts):
                x = _control_rate(g, t0, s0)
                rates.append({**x, "control_hz": hz, "control_rate_share": x["control_rate_hz"] / hz})
            writing = groups[0].request("executive.query", "state", timeout=10.0).data.get("state")
            resp = _wait_response(groups[0], r["request_id"])
            out[str(n)] = {"idle_cpu_percent": idle, "idle_pss_mb": pss, "idle_s": idle_s, "rates": rates,
                           "first_setpoint_ms": r["first_setpoint_ms"], "writer_state_after": writing,
                           "written_ok": None if resp is None else bool(resp.get("ok")),
                           "written_text": None if resp is None else str(resp.get("text"))[:300],
                           "writer_control_rate_share": rates[0]["control_rate_share"]}
    return out


# ------------------------------------------------------------------------------------------------ all
def bench_scale(data: str | Path | None = None, *, sizes: tuple[int, ...] = (10, 100, 1000, 10_000),
                lengths: tuple[int, ...] = (1, 5, 20), robots: tuple[int, ...] = (1, 2, 4), n_real: int = 200,
                reps: int = 20, label_reps: int = 5, command_reps: int = 3, idle_s: float = 10.0,
                rate_s: float = 5.0, write_digits: int = 10,
                parts: tuple[str, ...] = ("memory", "commands", "robots"), seed: int = 0,
                body: Any = None, progress: bool = True) -> dict[str, Any]:
    """The three parts of the module docstring; ``parts`` picks some. The goals of :data:`GOALS` are judged
    in ``judged`` (and by :func:`rows`, the table of ``isac bench scale`` and of ``isac bench all``)."""
    unknown = set(parts) - {"memory", "commands", "robots"}
    if unknown:
        raise ValueError(f"parts are memory, commands, robots; not {sorted(unknown)}")
    load = os.getloadavg()
    models, info = make_models(data, n=n_real, seed=seed, body=body, progress=progress)
    r: dict[str, Any] = {"models": info, "loadavg_start": list(load)}
    if "memory" in parts:
        r["memory"] = bench_memory(models, sizes, reps=reps, label_reps=label_reps, progress=progress)
    if "commands" in parts:
        r["commands"] = bench_commands(models, lengths, reps=command_reps)
    if "robots" in parts:
        r["robots"] = bench_robots(models, robots, idle_s=idle_s, rate_s=rate_s, write=write_digits)
    r["loadavg_end"] = list(os.getloadavg())
    r["judged"] = judge(r)
    return r


def judge(r: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """The goals of :data:`GOALS` on a result: ``{goal: {"value", "bound", "met"}}`` (a part not run: absent)."""
    from isac_arch.bench.table import at_least, at_most

    values: dict[str, Any] = {}
    mem = r.get("memory")
    if mem:
        lo, hi = mem[min(mem, key=int)], mem[max(mem, key=int)]
        values["retrieval_ratio"] = hi["retrieval_ms_p50"] / lo["retrieval_ms_p50"]
        values["labelling_ratio"] = hi["labelling_ms_p50"] / lo["labelling_ms_p50"]
    cmd = r.get("commands")
    if cmd:
        n = max((k for k in cmd if k.isdigit()), key=int)
        values["first_setpoint_ms_longest"] = cmd[n]["first_setpoint_ms_p50"]
    rob = r.get("robots")
    if rob:
        values["control_rate_share_most_robots"] = rob[max(rob, key=int)]["writer_control_rate_share"]
    out = {}
    for k, v in values.items():
        op, bound = GOALS[k]
        out[k] = {"value": v, "bound": bound, "met": at_most(v, bound) if op == "<=" else at_least(v, bound)}
    return out


# ------------------------------------------------------------------------------------------------- rows
def _across(d: dict[str, Any], key: str, fmt: str) -> str:
    keys = sorted((k for k in d if k.isdigit()), key=int)
    return " / ".join("-" if d[k].get(key) is None else format(d[k][key], fmt) for k in keys)


def rows(r: dict[str, Any]) -> list[Any]:
    """The table of ``isac bench scale``; the rows with a goal judge :data:`GOALS` (``r["judged"]``)."""
    from isac_arch.bench.table import Row

    j = r.get("judged") or judge(r)
    m = r["models"]
    out = [Row("real models (taught through the arm, learned), then stored as distinct copies",
               f"{m['n_real']} from {Path(m['data']).name}; one learning {m['learn_ms_p50']:.0f} ms p50 "
               f"(max {m['learn_ms_max']:.0f}); {m['model_bytes_mean'] / 1e3:.0f} kB of arrays each")]
    mem = r.get("memory")
    if mem:
        sizes = " / ".join(f"{int(k):,}" for k in sorted(mem, key=int))
        out += [
            Row(f"behaviour models in memory ({sizes}): store one, p50", _across(mem, "store_ms_p50", ".1f") + " ms"),
            Row("  isac memory ls (the command, start to end)", _across(mem, "memory_ls_s", ".2f") + " s"),
            Row("  the LTM agent's listing of every behaviour model", _across(mem, "agent_list_ms", ".0f") + " ms"),
            Row("  retrieval for a command (newest model of the label, then it), p50",
                _across(mem, "retrieval_ms_p50", ".1f") + " ms"),
            Row("  labelling a demonstration (learn, label, store), p50", _across(mem, "labelling_ms_p50", ".0f")
                + " ms"),
            Row("  PSS of the LTM agent + the executive" + (" (one process, both)" if any(
                m.get("shared_process") for m in mem.values()) else ""), " / ".join(
                f"{mem[k]['pss_mb']['ltm']:.0f}" if mem[k].get("shared_process") else
                f"{mem[k]['pss_mb']['ltm']:.0f}+{mem[k]['pss_mb']['executive']:.0f}" for k in sorted(mem, key=int))
                + " MB"),
            Row("  long-term memory file", _across(mem, "ltm_file_mb", ",.0f") + " MB"),
            Row("  opening it as the LTM agent starts (its check at open; the whole file's)",
                _across(mem, "open_s", ".2f") + " s (" + _across(mem, "open_full_check_s", ".2f") + " s)"),
        ]
        lo, hi = min(mem, key=int), max(mem, key=int)
        for key, name in (("retrieval", "retrieval"), ("labelling", "labelling")):
            g = j.get(f"{key}_ratio", {})
            out.append(Row(f"{name} p50 at {int(hi):,} models / at {int(lo):,}",
                           f"{g.get('value', float('nan')):.2f}x ({mem[hi][key + '_ms_p50']:.1f} / "
                           f"{mem[lo][key + '_ms_p50']:.1f} ms)", "≤ 2x", g.get("met")))
    cmd = r.get("commands")
    if cmd:
        longest = max((k for k in cmd if k.isdigit()), key=int)
        w = cmd.get("warm_up") or {}
        if w.get("first_setpoint_ms") is not None:
            out.append(Row("the group's first command (write 1) → first setpoint (not in the p50s below)",
                           f"{w['first_setpoint_ms']:.0f} ms"))
        for k in sorted((k for k in cmd if k.isdigit()), key=int):
            c = cmd[k]
            g = j.get("first_setpoint_ms_longest", {}) if k == longest else {}
            out.append(Row(f"command of {k} digit{'s' * (k != '1')} → first setpoint p50 (max; {c['answered_ok']}/"
                           f"{c['reps']} written)", f"{c['first_setpoint_ms_p50']:.0f} ms "
                           f"({c['first_setpoint_ms_max']:.0f})", *(("≤ 250 ms", g.get("met")) if g else ())))
            for why in c.get("failures", []):
                out.append(Row("  not written whole", why[:110]))
    rob = r.get("robots")
    if rob:
        most = max(rob, key=int)
        for k in sorted(rob, key=int):
            x = rob[k]
            out.append(Row(f"{k} robot{'s' * (k != '1')}: idle CPU of each group (% of one core)",
                           " / ".join(f"{c:.1f}" for c in x["idle_cpu_percent"]) + " %"))
            rates = x["rates"]
            others = ("; the others " + ", ".join(f"{q['control_rate_hz']:.0f}" for q in rates[1:]) + " Hz"
                      if rates[1:] else "")
            g = j.get("control_rate_share_most_robots", {}) if k == most else {}
            out.append(Row(f"{k} robot{'s' * (k != '1')}: control rate while robot 1 writes",
                           f"{x['writer_control_rate_share']:.1%} of {rates[0]['control_hz']:.0f} Hz{others}",
                           *(("≥ 99 %", g.get("met")) if g else ())))
    return out


def run(**kw: Any) -> dict[str, Any]:
    """``bench_scale`` for :mod:`isac_arch.bench.registry` (``isac bench all``)."""
    return bench_scale(**kw)
