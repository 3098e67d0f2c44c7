"""``isac teach``, ``isac page ...``, ``isac render``: the simulated arm, against a running group."""

from __future__ import annotations

import json
import random
import time
import uuid
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from ..blackboard import QueryFailed
from .common import ConfigOpt, JsonOpt, connected, console, fail, get_config, print_json

page_app = typer.Typer(help="The page the arm writes on: save it as PNG, export the ink, clear it.",
                       no_args_is_help=True)


def pick_digit(label: str | None, *, sample: str | None = None, file: Path | None = None,
               seed: int | None = None) -> dict[str, Any]:
    """A digit record (shared format) from ``file`` (default: the shipped subset)."""
    from isac_sim.digits import DEFAULT_SUBSET, iter_records

    recs = list(iter_records(file if file is not None else DEFAULT_SUBSET))
    where = file if file is not None else "the shipped subset"
    if sample:
        for r in recs:
            if r["id"] == sample:
                return r
        raise KeyError(f"no digit with id {sample!r} in {where}")
    cands = [r for r in recs if label is None or r["label"] == label]
    if not cands:
        raise KeyError(f"no digit labelled {label!r} in {where}")
    return random.Random(seed).choice(cands) if seed is not None else cands[0]


def teach_digit(bb: Any, record: dict[str, Any], *, label: str | None, size_mm: float = 40.0,
                at: tuple[float, float] | None = None, timeout: float = 120.0,
                wait_model: bool = True) -> dict[str, Any]:
    """Teach one digit through the running group and wait until it is stored (and learned)."""
    tid = "teach-" + uuid.uuid4().hex[:10]
    ev_q = __import__("queue").Queue()
    bb.subscribe(bb.pattern("event"), ev_q)
    bb.subscribe(bb.pattern("error"), ev_q)
    time.sleep(0.15)
    t0 = time.perf_counter()
    args: dict[str, Any] = {"record": record, "label": label, "size_mm": size_mm, "id": tid}
    if at is not None:
        args["at"] = list(at)
    r = bb.request(bb.key("actuator.query"), "teach", args, timeout=timeout)
    if not r.ok:
        raise RuntimeError(r.error)
    out: dict[str, Any] = {"teach": r.data, "teach_s": time.perf_counter() - t0}
    deadline = time.time() + timeout
    want = {"episode_stored"} | ({"model_learned", "label_needed"} if wait_model else set())
    while time.time() < deadline:
        try:
            m = ev_q.get(timeout=0.5)
        except Exception:
            continue
        if getattr(m.payload, "request_id", None) != tid:
            continue
        if m.env.kind == "error":
            if m.payload.code in ("demonstration_not_recorded", "episode_not_stored"):
                raise RuntimeError(f"teaching {tid}: {m.payload.message}")
            out.setdefault("errors", []).append(m.payload.message)
            continue
        name = m.payload.name
        if name == "episode_stored":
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


def teach_cmd(
    label: Annotated[str, typer.Argument(help="What the teacher writes, e.g. 6 (kept for evaluation only)")],
    sample: Annotated[Optional[str], typer.Option(help="Digit id in the file")] = None,
    file: Annotated[Optional[Path], typer.Option(help="A file in the shared digit format (.jsonl[.gz])")] = None,
    size: Annotated[float, typer.Option(help="Digit height on the page, mm")] = 40.0,
    at: Annotated[Optional[str], typer.Option(help="Centre of the digit on the page, 'X,Y' mm (default: 105,150, the writing band's centre)")] = None,
    seed: Annotated[Optional[int], typer.Option(help="Pick a random digit of that label with this seed")] = None,
    config: ConfigOpt = None,
    json_: JsonOpt = False,
) -> None:
    """Kinesthetic teaching: the teacher drags the arm's pen along a digit; the robot learns what it was."""
    cfg = get_config(config)
    try:
        rec = pick_digit(label, sample=sample, file=file, seed=seed)
    except (KeyError, OSError, ValueError) as exc:
        fail(str(exc), 2)
        return
    xy = tuple(float(v) for v in at.split(",")) if at else None
    if xy is not None and len(xy) != 2:
        fail(f"--at wants X,Y in mm, got {at!r}", 2)
    with connected(cfg) as bb:
        try:
            out = teach_digit(bb, rec, label=label, size_mm=size, at=xy)  # type: ignore[arg-type]
        except (RuntimeError, TimeoutError, QueryFailed) as exc:
            fail(str(exc))
            return
    if json_:
        print_json(out)
        return
    console.print(f"taught {rec['id']} (writer {rec['writer']}): episode {out.get('episode')} "
                  f"with {out.get('n_samples')} samples", highlight=False)
    if out.get("result") == "model_learned":
        console.print(f"learned behaviour model {out['model']}: this is a [bold]{out['label']}[/] "
                      f"(confidence {out['confidence']:.2f}, learning {out.get('learning_s', 0) * 1e3:.0f} ms)")
    else:
        console.print(f"[yellow]{out.get('text') or 'no label: ' + json.dumps(out.get('evidence'))}[/]")


def _actuator(cfg: Any, op: str, args: dict[str, Any]) -> dict[str, Any]:
    with connected(cfg) as bb:
        try:
            r = bb.request(bb.key("actuator.query"), op, args, timeout=30.0)
        except QueryFailed as exc:
            fail(str(exc))
            raise
    if not r.ok:
        fail(r.error or op)
    return r.data


@page_app.command("save")
def page_save(file: Annotated[Path, typer.Argument(help="PNG to write")], config: ConfigOpt = None) -> None:
    """Render the page (the ink the arm left) to a PNG."""
    d = _actuator(get_config(config), "page_save", {"path": str(file.resolve())})
    console.print(f"saved {d['path']} ({d['n_strokes']} strokes)")


@page_app.command("export")
def page_export(file: Annotated[Path, typer.Argument(help=".jsonl to write (shared digit format, mm)")],
                config: ConfigOpt = None) -> None:
    """Export the ink as strokes in mm, in the JSON-lines format of the shared digits."""
    d = _actuator(get_config(config), "page_export", {"path": str(file.resolve())})
    console.print(f"exported {d['n_strokes']} strokes to {d['path']}")


@page_app.command("clear")
def page_clear(config: ConfigOpt = None) -> None:
    """Take a fresh sheet of paper."""
    d = _actuator(get_config(config), "page_clear", {})
    console.print(f"cleared {d['cleared_strokes']} strokes")


def render_cmd(file: Annotated[Path, typer.Argument(help="PNG to write")],
               camera: Annotated[str, typer.Option(help="MJCF camera: scene or page")] = "scene",
               config: ConfigOpt = None) -> None:
    """Render the arm at the paper, offscreen (MUJOCO_GL=osmesa), to a PNG."""
    d = _actuator(get_config(config), "render", {"path": str(file.resolve()), "camera": camera})
    console.print(f"rendered {d['path']}")


def reset_cmd(config: ConfigOpt = None) -> None:
    """Clear an emergency stop: the arm takes setpoints again."""
    d = _actuator(get_config(config), "reset", {})
    console.print(f"reset (estopped: {d['estopped']})")
