"""``isac teach``, ``isac observe``, ``isac render``, ``isac reset``: the simulated arm, against a running group.

What can be taught comes from the installed skills' teachers (``isac teach --list``); what can be observed
from their observers (``isac observe --list``). Files are written here, by the CLI: the group only sends
their content.
"""

from __future__ import annotations

import gzip
import json
import queue
import time
import uuid
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from ..blackboard import QueryFailed
from .common import ConfigOpt, JsonOpt, check_out_file, connected, console, fail, get_config, print_json

__all__ = ["teach", "actuator_request", "check_person", "remembered_person", "parse_sets", "parse_xy", "teach_cmd",
           "observe_cmd", "render_cmd", "reset_cmd"]

#: the longest name of a person who teaches (``isac teach --by NAME``)
PERSON_MAX_CHARS = 40
#: where the folder remembers who teaches (in its data dir, as the group of the folder is found from it)
PERSON_FILE = "teaching.json"


def check_person(name: str) -> str:
    """``name`` as the person who teaches, or ValueError saying what a name must be: 1 to
    :data:`PERSON_MAX_CHARS` printable characters, no space at either end."""
    if not (0 < len(name) <= PERSON_MAX_CHARS) or not name.isprintable() or name != name.strip():
        raise ValueError(f"--by wants a short printable name (1-{PERSON_MAX_CHARS} characters, no control "
                         f"character, no space at either end; --by '' forgets it); got {name!r}")
    return name


def remembered_person(cfg: Any, by: str | None) -> str | None:
    """Who teaches: ``by`` when given (then remembered for the folder: a plain ``isac teach`` there teaches as that
    person, as a plain ``isac ps`` finds the group's port), ``--by ''`` forgets; else the one remembered, or None.

    Kept in ``<paths.data_dir>/teaching.json``. Raises ValueError for a bad name, OSError if it cannot be kept."""
    path = Path(cfg.paths.data_dir) / PERSON_FILE
    if by is None:
        try:
            person = json.loads(path.read_text(encoding="utf-8")).get("person")
        except (OSError, ValueError, AttributeError):
            return None
        try:
            return check_person(person) if isinstance(person, str) else None
        except ValueError:
            return None  # a hand-edited file: teach unnamed rather than refuse
    if by == "":
        path.unlink(missing_ok=True)
        return None
    check_person(by)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"person": by}) + "\n", encoding="utf-8")
    return by


def parse_sets(sets: list[str] | None) -> dict[str, Any]:
    """``["key=value", ...]`` as a dict; a value that parses as JSON (a number, a list) is taken as such."""
    out: dict[str, Any] = {}
    for s in sets or []:
        k, eq, v = s.partition("=")
        if not eq or not k:
            raise ValueError(f"--set wants key=value, got {s!r}")
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


def parse_xy(text: str) -> list[float]:
    """``"X,Y"`` in mm as two finite numbers, or ValueError saying what was expected."""
    import math

    parts = text.split(",")
    try:
        xy = [float(v) for v in parts]
    except ValueError:
        xy = []
    if len(xy) != 2 or not all(math.isfinite(v) for v in xy):
        raise ValueError(f"--at wants X,Y in mm on the work surface (two numbers, e.g. --at 60,120); got {text!r}")
    return xy


def teach(bb: Any, item: str, args: dict[str, Any] | None = None, *, teacher: str | None = None,
          person: str | None = None, timeout: float = 120.0, wait_model: bool = True) -> dict[str, Any]:
    """Teach ``item`` through the running group and wait until it is stored (and learned); ``person``: who teaches
    (stored in the episode's and its models' meta), None for an unnamed teaching.

    Returns what happened: the actuator's answer (``teach``), the episode, and the model learned (or why
    not). Raises :class:`RuntimeError` when the demonstration could not be made or stored.
    """
    tid = "teach-" + uuid.uuid4().hex[:10]
    ev_q: queue.Queue = queue.Queue()
    bb.subscribe(bb.pattern("event"), ev_q)
    bb.subscribe(bb.pattern("error"), ev_q)
    time.sleep(0.15)
    t0 = time.perf_counter()
    req: dict[str, Any] = {"item": item, "args": dict(args or {}), "id": tid}
    if teacher:
        req["teacher"] = teacher
    if person:
        req["person"] = person
    r = bb.request(bb.key("actuator.query"), "teach", req, timeout=timeout)
    if not r.ok:
        raise RuntimeError(r.error)
    out: dict[str, Any] = {"teach": r.data, "teach_s": time.perf_counter() - t0}
    deadline = time.time() + timeout
    want = {"episode_stored"} | ({"model_learned", "label_needed"} if wait_model else set())
    while time.time() < deadline:
        try:
            m = ev_q.get(timeout=0.5)
        except queue.Empty:
            continue
        if getattr(m.payload, "name", None) == "agent_exited" and m.env.source == "supervisor":
            # the agents that store and learn the demonstration: without them no answer would ever come
            who = m.payload.data.get("agent")
            if who in ("encoder", "ltm") and "episode" not in out:
                raise RuntimeError(f"teaching {tid}: the {who} agent exited before the demonstration was stored; "
                                   "nothing was stored: teach it again")
            if who == "executive" and wait_model:
                # whether the restarted executive heard episode_stored is a race: say what is known instead
                kept = (f"episode {out['episode']} is stored, unlearned" if "episode" in out else
                        "the demonstration may still be stored, unlearned")
                raise RuntimeError(f"teaching {tid}: the central executive exited before it learned from this "
                                   f"demonstration ({kept}): teach it again")
            continue
        if getattr(m.payload, "request_id", None) != tid:
            continue
        if m.env.kind == "error":
            if m.payload.code in ("demonstration_not_recorded", "episode_not_stored", "demonstration_incomplete"):
                raise RuntimeError(f"teaching {tid}: {m.payload.message}")
            out.setdefault("errors", []).append(m.payload.message)
            continue
        name = m.payload.name
        if name == "teach_finished":
            out["meta"] = m.payload.data.get("meta", {})
            if m.payload.data.get("person"):
                out["person"] = m.payload.data["person"]
        elif name == "episode_stored":
            out["episode"] = m.payload.data["id"]
            out["n_samples"] = m.payload.data.get("n_samples")
            if not wait_model:
                return out
        elif name in ("model_learned", "label_needed"):
            out["result"] = name
            out.update({k: v for k, v in m.payload.data.items() if k in ("model", "label", "confidence",
                                                                         "evidence", "learning_s", "text")})
            out["total_s"] = time.perf_counter() - t0
            return out
    raise TimeoutError(f"teaching {tid}: no {' / '.join(sorted(want))} within {timeout} s; got {out}")


def _record_from_file(file: Path, item: str, sample: str | None) -> dict[str, Any]:
    """One JSON record of a ``.jsonl`` / ``.jsonl.gz`` file: ``id == sample``, else the first ``label == item``."""
    opener = gzip.open if file.suffix == ".gz" else open
    with opener(file, "rt", encoding="utf-8") as fh:
        for n, line in enumerate(fh, 1):
            if not line.strip():
                continue
            try:
                rec = json.loads(line)
            except json.JSONDecodeError as exc:
                raise ValueError(f"{file}:{n}: not JSON ({exc.msg})") from None
            if (sample is not None and rec.get("id") == sample) or (sample is None and rec.get("label") == item):
                return rec
    raise ValueError(f"no record {'with id ' + repr(sample) if sample else 'labelled ' + repr(item)} in {file}")


def actuator_request(cfg: Any, op: str, args: dict[str, Any], *, timeout: float = 30.0) -> Any:
    """One request to the actuator; a failure is printed as one line and exits 1."""
    with connected(cfg) as bb:
        try:
            r = bb.request(bb.key("actuator.query"), op, args, timeout=timeout)
        except QueryFailed as exc:
            fail(str(exc))
            raise
    if not r.ok:
        fail(r.error or op)
    return r


#: a teacher of more items than this lists their names on one line (their descriptions say the same of each)
_ITEMS_LISTED = 6


def teacher_lines(teachers: list[dict[str, Any]]) -> list[str]:
    """``isac teach --list``: each teacher in a line, then its items: each with its description when it has a
    few, else their names on one line; what every description says alike (its ``(...)`` hint) is said once."""
    import re

    out = []
    for t in teachers:
        items = t["items"]
        hints = {m.group(1) if (m := re.search(r"\s*\(([^()]*)\)$", v)) else None for v in items.values()}
        hint = hints.pop() if len(hints) == 1 and len(items) > 1 else None
        out.append(f"{t['name']} (skill {t['skill']}): {t['description']}")
        if len(items) > _ITEMS_LISTED:
            out.append("  " + " ".join(items))
        else:
            out += [f"  {k:8s} {v[:len(v) - len(hint) - 2].rstrip() if hint else v}" for k, v in items.items()]
        if hint:
            out.append(f"  ({hint})")
    return out


def teach_cmd(
    item: Annotated[Optional[str], typer.Argument(help="What to demonstrate, e.g. 6 (see --list); what the teacher "
                                                       "means is kept for evaluation only")] = None,
    teacher: Annotated[Optional[str], typer.Option(help="The teacher (default: the one that teaches ITEM)")] = None,
    sample: Annotated[Optional[str], typer.Option(help="A record id: of --file, or of the teacher's own examples")] = None,
    file: Annotated[Optional[Path], typer.Option(help="Records of your own (.jsonl[.gz], the teacher's format): "
                                                      "the one with --sample, else the first whose label is ITEM")] = None,
    size: Annotated[Optional[float], typer.Option("--size", help="Size of the demonstration, mm")] = None,
    at: Annotated[Optional[str], typer.Option(help="Where on the work surface, 'X,Y' mm (default: the teacher's)")] = None,
    seed: Annotated[Optional[int], typer.Option(help="Pick a random example of ITEM with this seed")] = None,
    set_: Annotated[Optional[list[str]], typer.Option("--set", help="Any other teacher argument, key=value")] = None,
    by: Annotated[Optional[str], typer.Option("--by", metavar="NAME", help="Who is teaching: stored with the "
                                              "episode and its models, remembered for this folder ('' forgets)")] = None,
    list_: Annotated[bool, typer.Option("--list", help="What the installed teachers can teach")] = False,
    config: ConfigOpt = None,
    json_: JsonOpt = False,
) -> None:
    """Kinesthetic teaching: a teacher drags the arm along a demonstration; the robot learns what it was."""
    cfg = get_config(config)
    if list_ or item is None:
        teachers = actuator_request(cfg, "teachers", {}).data["teachers"]
        if json_:
            print_json(teachers)
            return
        if not teachers:
            console.print("no teacher is installed: install a skill that ships one (`isac skills`)")
        for line in teacher_lines(teachers):
            console.print(line, highlight=False, markup=False)
        if item is None and not list_:
            fail("say what to teach: isac teach ITEM (the list above)", 2)
        return
    try:
        args = parse_sets(set_)
        if size is not None:
            if not size > 0:
                raise ValueError(f"--size must be positive, got {size}")
            args["size_mm"] = size
        if at is not None:
            args["at"] = parse_xy(at)
        if seed is not None:
            args["seed"] = seed
        if file is not None:
            try:
                args["record"] = _record_from_file(file, item, sample)
            except OSError as exc:
                raise ValueError(f"cannot read --file {file}: {exc.strerror or exc}") from None
        elif sample is not None:
            args["sample"] = sample
        if by:
            check_person(by)  # refused before anything is kept ('' forgets)
    except (OSError, ValueError) as exc:
        fail(str(exc), 2)
        return
    try:
        person = remembered_person(cfg, by)
    except OSError as exc:
        fail(f"cannot remember --by {by!r} in {Path(cfg.paths.data_dir) / PERSON_FILE}: {exc.strerror or exc}")
        return
    with connected(cfg) as bb:
        try:
            out = teach(bb, item, args, teacher=teacher, person=person)
        except (RuntimeError, TimeoutError, QueryFailed) as exc:
            fail(str(exc))
            return
    if json_:
        print_json(out)
        return
    for line in taught_lines(item, out):
        console.print(line, highlight=False)


def taught_lines(item: str, out: dict[str, Any]) -> list[str]:
    """What ``isac teach ITEM`` prints of the actuator's answer ``out`` (rich markup): the episode, then the model
    and the label it found ("labelled a", not "this is a a"), or why there is no label."""
    meta = out.get("meta") or {}
    what = ", ".join(f"{k} {v}" for k, v in meta.items() if k != "label")
    by = f" by {out['person']}" if out.get("person") else ""
    lines = [f"taught {item}{by}{' (' + what + ')' if what else ''}: episode {out.get('episode')} "
             f"with {out.get('n_samples')} samples"]
    if out.get("result") == "model_learned":
        lines.append(f"learned behaviour model {out['model']}: labelled [bold]{out['label']}[/] "
                     f"(confidence {out['confidence']:.2f}, learning {out.get('learning_s', 0) * 1e3:.0f} ms)")
    else:
        lines.append(f"[yellow]{out.get('text') or 'no label: ' + json.dumps(out.get('evidence'))}[/]")
    return lines


def observe_cmd(
    observer: Annotated[Optional[str], typer.Argument(help="An observer (see --list)")] = None,
    op: Annotated[str, typer.Argument(help="read, clear, or one of the observer's operations")] = "read",
    set_: Annotated[Optional[list[str]], typer.Option("--set", help="An argument of the operation, key=value")] = None,
    out: Annotated[Optional[Path], typer.Option(help="Write the operation's file (e.g. a PNG) here")] = None,
    list_: Annotated[bool, typer.Option("--list", help="The observers and their operations")] = False,
    config: ConfigOpt = None,
) -> None:
    """What the actuator's observers (installed by skills) see: ``isac observe NAME read``."""
    cfg = get_config(config)
    if list_ or observer is None:
        st = actuator_request(cfg, "state", {}).data
        print_json({"observers": sorted(st.get("observers", {}))})
        return
    try:
        args = parse_sets(set_)
    except ValueError as exc:
        fail(str(exc), 2)
        return
    if out is not None:
        check_out_file(out)
    r = actuator_request(cfg, "observe", {"observer": observer, "op": op, "args": args})
    if r.arrays:
        if out is None:
            fail(f"{observer}.{op} returns a file ({', '.join(r.arrays)}): give --out FILE", 2)
            return
        data = next(iter(r.arrays.values())).to_numpy()
        out.write_bytes(data.tobytes())
        console.print(f"wrote {out} ({data.size:,} bytes)")
        return
    print_json(r.data)


def render_cmd(file: Annotated[Path, typer.Argument(help="PNG to write")],
               camera: Annotated[Optional[str], typer.Option(
                   help="One of the body's cameras (isac ps shows the body; default its first)")] = None,
               config: ConfigOpt = None) -> None:
    """Render the arm offscreen (MUJOCO_GL=osmesa) to a PNG."""
    check_out_file(file, "the picture")
    r = actuator_request(get_config(config), "render", {"camera": camera})
    png = r.arrays["png"].to_numpy()
    file.write_bytes(png.tobytes())
    console.print(f"rendered {file} ({png.size:,} bytes)")


def reset_cmd(config: ConfigOpt = None) -> None:
    """Clear an emergency stop: the arm takes setpoints again."""
    d = actuator_request(get_config(config), "reset", {}).data
    if d.get("was"):
        console.print(f"emergency stop cleared (the arm had stopped: {d['was']}); it takes setpoints again",
                      highlight=False)
    else:
        console.print("the arm was not stopped: nothing to clear", highlight=False)
