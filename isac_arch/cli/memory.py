"""``isac memory ...`` and ``isac skills``: inspect and correct long-term memory.

Reading works whether the group runs or not: through the LTM agent (``ltm.query``) when it answers, else
straight from the SQLite file opened read-only. Changes go through the LTM agent when the group runs, so
they are serialised with the agent's own writes and announced on ``ltm.changed``; when no group is
reachable they are made on the file directly. Which one was used is printed (``via``).
"""

from __future__ import annotations

import base64
import json
import sqlite3
import sys
import time
from contextlib import contextmanager
from dataclasses import dataclass, field
from datetime import datetime
from pathlib import Path
from typing import Annotated, Any, Iterator, Optional

import numpy as np
import typer
from rich.table import Table

from ..blackboard import Blackboard, QueryFailed
from ..config import Config
from ..memory.ltm import MEMORIES, LtmStore, open_check
from .common import (ConfigOpt, JsonOpt, client_endpoints, console, err_console, fail, get_config, print_json,
                     reachable)

__all__ = ["memory_app", "skills_cmd", "LtmAccess", "open_ltm", "group_reachable"]

memory_app = typer.Typer(help="Inspect and correct long-term memory.", no_args_is_help=True)

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: arrays named like this that hold PNG bytes (uint8, 1-D) are exported as .png files
PNG_ARRAY_PREFIXES = ("figure_", "png_")


# --------------------------------------------------------------------------------------------------
# Reaching LTM: through the agent when the group runs, else the file.
# --------------------------------------------------------------------------------------------------
def _endpoints(cfg: Config) -> list[str]:
    return client_endpoints(cfg)


def group_reachable(cfg: Config, timeout: float = 0.5) -> bool:
    """Is something listening on the group's router endpoint? (See :func:`.common.reachable`.)"""
    return reachable(client_endpoints(cfg), timeout)


@dataclass
class LtmAccess:
    """One CLI verb's way to long-term memory: ``via`` is ``"agent"`` or ``"file"``."""

    via: str
    cfg: Config
    bb: Blackboard | None = None
    store: LtmStore | None = None
    note: str = ""
    _key: str = field(default="", repr=False)

    def _call(self, op: str, args: dict[str, Any], timeout: float = 10.0) -> tuple[Any, dict[str, np.ndarray]]:
        assert self.bb is not None
        try:
            r = self.bb.request(self._key, op, args, timeout=timeout)
        except QueryFailed as exc:
            raise RuntimeError(f"the LTM agent did not answer {op!r}: {exc}") from None
        if not r.ok:
            raise LookupError(r.error)
        return r.data, {k: v.to_numpy() for k, v in r.arrays.items()}

    def list(self, **filters: Any) -> list[dict[str, Any]]:
        if self.via == "agent":
            return self._call("list", filters)[0]
        assert self.store is not None
        return [e.to_dict() for e in self.store.list(**filters)]

    def get(self, entry_id: str, *, arrays: bool = True) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
        if self.via == "agent":
            return self._call("get", {"id": entry_id, "arrays": arrays})
        assert self.store is not None
        try:
            e = self.store.get(entry_id, arrays=arrays)
        except KeyError as exc:
            raise LookupError(exc.args[0]) from None
        except sqlite3.DatabaseError as exc:  # a damaged array the open's check left to its read (a large file)
            raise LookupError(self.store._corrupt(str(exc))) from None
        return e.to_dict(), e.arrays

    def relabel(self, entry_id: str, label: str) -> dict[str, Any]:
        if self.via == "agent":
            return self._call("relabel", {"id": entry_id, "label": label})[0]
        assert self.store is not None
        try:
            return self.store.relabel(entry_id, label).to_dict()
        except (KeyError, ValueError) as exc:
            raise LookupError(exc.args[0]) from None

    def delete(self, entry_id: str) -> None:
        if self.via == "agent":
            self._call("delete", {"id": entry_id})
            return
        assert self.store is not None
        try:
            self.store.delete(entry_id)
        except KeyError as exc:
            raise LookupError(exc.args[0]) from None


@contextmanager
def open_ltm(cfg: Config, *, write: bool, wait_s: float = 5.0) -> Iterator[LtmAccess]:
    """Long-term memory for one CLI verb, through the LTM agent if the group runs, else the file.

    Parameters
    ----------
    cfg : Config
    write : bool
        The verb changes LTM. If the group runs but its LTM agent does not answer (restarting), wait up to
        ``wait_s`` for it; then fall back to the file (SQLite serialises concurrent writes; the change is
        then not announced on ``ltm.changed``, which the note says).
    """
    bb = None
    if group_reachable(cfg):
        try:
            bb = Blackboard.connect(cfg, source="cli-memory", role="client", connect=_endpoints(cfg))
        except Exception:
            bb = None
    try:
        note, agent_up = "", False
        if bb is not None:
            key = bb.key("ltm.query")
            deadline = time.monotonic() + (wait_s if write else 1.5)
            while not agent_up:
                try:
                    agent_up = bb.request(key, "ping", timeout=1.0).ok
                except QueryFailed:
                    if time.monotonic() > deadline:
                        break
                    time.sleep(0.2)
            if agent_up:
                yield LtmAccess("agent", cfg, bb=bb, _key=key)
                return
            note = ("the group runs but its LTM agent does not answer on ltm.query; using the file directly"
                    + (" (the change is not announced on ltm.changed)" if write else ""))
        path = Path(cfg.paths.ltm)
        if not path.exists():
            fail(f"no long-term memory at {path} (paths.ltm): nothing was stored yet, or the config points "
                 f"elsewhere; pass the group's config with --config")
        try:
            store = LtmStore(path, readonly=not write, check=open_check(path))
        except Exception as exc:
            fail(f"cannot open {path}: {exc}")
            raise
        try:
            yield LtmAccess("file", cfg, store=store, note=note)
        finally:
            store.close()
    finally:
        if bb is not None:
            bb.close()


def _cli_hint(message: str) -> str:
    return message.replace("List them with LtmStore.list().", "List them with `isac memory ls`.")


def _say_via(acc: LtmAccess, json_: bool) -> None:
    if acc.note:
        err_console.print(f"[yellow]note:[/] {acc.note}", highlight=False)
    if not json_:
        where = "the LTM agent" if acc.via == "agent" else f"the file {acc.cfg.paths.ltm}"
        err_console.print(f"[dim]via {where}[/]", highlight=False)


def _time(t: float) -> str:
    return datetime.fromtimestamp(t).strftime("%Y-%m-%d %H:%M:%S")


# --------------------------------------------------------------------------------------------------
# isac memory ...
# --------------------------------------------------------------------------------------------------
@memory_app.command("ls")
def ls_cmd(
    kind: Annotated[Optional[str], typer.Option("--kind", help="Memory: procedural, semantic or episodic")] = None,
    label: Annotated[Optional[str], typer.Option(help="Only entries with this label")] = None,
    entry_kind: Annotated[Optional[str], typer.Option("--entry-kind",
                                                      help="Entry kind, e.g. demonstration, behaviour_model")] = None,
    skill: Annotated[Optional[str], typer.Option(help="Only entries of this skill")] = None,
    status: Annotated[Optional[str], typer.Option(help="Only entries with this status, e.g. unlabelled")] = None,
    by: Annotated[Optional[str], typer.Option("--by", metavar="NAME",
                                              help="Only what this person taught (isac teach --by NAME)")] = None,
    limit: Annotated[Optional[int], typer.Option(help="At most this many (newest first)")] = None,
    config: ConfigOpt = None,
    json_: JsonOpt = False,
) -> None:
    """List LTM entries (oldest first; with --limit, the newest N)."""
    if kind is not None and kind not in MEMORIES:
        fail(f"--kind must be one of {', '.join(MEMORIES)}; got {kind!r}", 2)
    if limit is not None and limit < 0:
        fail(f"--limit must be >= 0; got {limit}", 2)
    if by is not None:
        from .arm import check_person

        try:
            check_person(by)
        except ValueError as exc:
            fail(str(exc).replace("; --by '' forgets it", ""), 2)
    cfg = get_config(config)
    # the table shows no meta: only --json asks for it (a behaviour model's is kilobytes; 10,000 of them are
    # what made a listing slow, not the rows)
    filters = {"memory": kind, "label": label, "kind": entry_kind, "skill": skill, "status": status,
               **({"person": by} if by is not None else {}), "limit": limit, "newest_first": limit is not None, "meta": json_}
    with open_ltm(cfg, write=False) as acc:
        _say_via(acc, json_)
        try:
            entries = acc.list(**filters)
        except (LookupError, RuntimeError, ValueError) as exc:
            fail(_cli_hint(str(exc)))
            return
    if limit is not None:
        entries = entries[::-1]
    if json_:
        print_json({"via": acc.via, "entries": entries})
        return
    _print_entries(entries)


def _print_entries(entries: list[dict[str, Any]]) -> None:
    """The listing as aligned columns, one space apart (no box: at 80 columns every column keeps its text).

    Formatted here, not by a rich Table: a Table measures every cell of every row, some 50 s for 30,000
    entries; this is the same columns in a fraction of a second."""
    # no memory column: the id's prefix says it (ep-, proc-, sem-)
    cols = ("id", "kind", "skill", "label", "status", "created", "arrays")
    cells = [(e["id"], e["kind"], e["skill"] or "-", e["label"] or "none", e["status"], _time(e["created"])[5:16],
              f"{len(e['array_names'])}" if e["array_names"] else "-") for e in entries]
    widths = [max([len(c)] + [len(r[i]) for r in cells]) for i, c in enumerate(cols)]
    console.print(f"long-term memory · {len(entries)} entries", highlight=False, markup=False, soft_wrap=True)
    console.print(" ".join(c.ljust(w) for c, w in zip(cols, widths)).rstrip(), style="bold underline",
                  highlight=False, markup=False, soft_wrap=True)
    if cells:
        console.file.write("\n".join(" ".join(c.ljust(w) for c, w in zip(r, widths)).rstrip() for r in cells) + "\n")
        console.file.flush()


@memory_app.command("show")
def show_cmd(
    entry_id: Annotated[str, typer.Argument(metavar="ID", help="Entry id, e.g. ep-000042")],
    config: ConfigOpt = None,
    json_: JsonOpt = False,
) -> None:
    """One entry: its fields, meta and arrays (dtype, shape, range)."""
    cfg = get_config(config)
    with open_ltm(cfg, write=False) as acc:
        _say_via(acc, json_)
        try:
            entry, arrays = acc.get(entry_id, arrays=True)
        except (LookupError, RuntimeError) as exc:
            fail(_cli_hint(str(exc)))
            return
    if json_:
        print_json({"via": acc.via, **entry})
        return
    t = Table(title=f"{entry['id']}", show_header=False)
    t.add_column("field", style="bold")
    t.add_column("value")
    for k in ("memory", "kind", "skill", "label", "status", "parent", "schema_version"):
        t.add_row(k, str(entry[k]) if entry[k] is not None else "-")
    t.add_row("created", _time(entry["created"]))
    t.add_row("updated", _time(entry["updated"]))
    console.print(t)
    meta_text = json.dumps(entry["meta"], indent=2)
    if len(meta_text) > 4000:
        meta_text = meta_text[:4000] + f"\n... ({len(meta_text)} characters; `isac memory export` writes it all)"
    console.print("[bold]meta[/]")
    console.print(meta_text, highlight=False, markup=False)
    if arrays:
        a = Table(title="arrays")
        for col in ("name", "dtype", "shape", "min", "max"):
            a.add_column(col)
        for name, arr in sorted(arrays.items()):
            numeric = arr.size and (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool)
            lo = f"{np.nanmin(arr):.4g}" if numeric and not np.all(np.isnan(arr.astype(float))) else "-"
            hi = f"{np.nanmax(arr):.4g}" if lo != "-" else "-"
            a.add_row(name, arr.dtype.str, "x".join(map(str, arr.shape)) or "()", lo, hi)
        console.print(a)


def _png_arrays(arrays: dict[str, np.ndarray]) -> dict[str, bytes]:
    out = {}
    for name, arr in arrays.items():
        if name.startswith(PNG_ARRAY_PREFIXES) and arr.dtype == np.uint8 and arr.ndim == 1:
            data = arr.tobytes()
            if data.startswith(PNG_SIGNATURE):
                out[name] = data
    return out


def _png_meta(meta: Any, prefix: str = "") -> dict[str, bytes]:
    """Meta strings that are base64 PNGs (JSON cannot hold bytes), by dotted path joined with ``_``."""
    out: dict[str, bytes] = {}
    if isinstance(meta, dict):
        for k, v in meta.items():
            out.update(_png_meta(v, f"{prefix}_{k}" if prefix else str(k)))
    elif isinstance(meta, str) and meta.startswith("iVBORw0KGgo"):  # base64 of the PNG signature
        try:
            data = base64.b64decode(meta, validate=True)
        except ValueError:
            return out
        if data.startswith(PNG_SIGNATURE):
            out[prefix] = data
    return out


def _caption(entry: dict[str, Any], name: str) -> list[str]:
    """What an exported picture shows, in three short lines: the entry, its label and confidence, the picture."""
    meta = entry.get("meta") or {}
    conf = meta.get("confidence")
    if conf is None:
        conf = (meta.get("recognised") or {}).get("confidence") if isinstance(meta.get("recognised"), dict) else None
    label = entry.get("label")
    return [f"{entry['id']}  {entry.get('kind') or ''}  skill {entry.get('skill') or '-'}",
            f"label {label if label is not None else '(none)'}  confidence "
            f"{f'{float(conf):.2f}' if isinstance(conf, (int, float)) else '-'}  {entry.get('status') or ''}",
            name]


def _labelled_png(data: bytes, entry: dict[str, Any], name: str) -> bytes | None:
    """The picture with :func:`_caption` in a band under it (scaled up to 320 px wide at least, so the words fit
    and a 24-pixel figure can be seen), as PNG bytes; None if it does not decode."""
    import cv2

    img = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    if img is None:
        return None
    if img.shape[1] < 320:
        k = int(np.ceil(320 / img.shape[1]))
        img = cv2.resize(img, (img.shape[1] * k, img.shape[0] * k), interpolation=cv2.INTER_NEAREST)
    lines = _caption(entry, name)
    band = np.full((18 * len(lines) + 8, img.shape[1], 3), 255, np.uint8)
    for i, text in enumerate(lines):
        cv2.putText(band, text, (6, 18 * (i + 1)), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (20, 20, 20), 1, cv2.LINE_AA)
    ok, out = cv2.imencode(".png", np.vstack([img, np.full((1, img.shape[1], 3), 160, np.uint8), band]))
    return out.tobytes() if ok else None


@memory_app.command("export")
def export_cmd(
    entry_id: Annotated[str, typer.Argument(metavar="ID", help="Entry id, e.g. proc-000003")],
    out: Annotated[Path, typer.Option("--out", "-o", help="The .npz to write (meta goes to the .json beside it)")],
    config: ConfigOpt = None,
    json_: JsonOpt = False,
) -> None:
    """Write an entry's arrays to FILE.npz, the entry (meta included) to FILE.json, and its PNGs beside them
    (arrays named figure_*/png_* holding PNG bytes, or base64 PNG strings in meta) as FILE-stem_NAME.png, each
    also as FILE-stem_NAME.labelled.png with the entry's id, kind, skill, label and confidence under it."""
    cfg = get_config(config)
    with open_ltm(cfg, write=False) as acc:
        _say_via(acc, json_)
        try:
            entry, arrays = acc.get(entry_id, arrays=True)
        except (LookupError, RuntimeError) as exc:
            fail(_cli_hint(str(exc)))
            return
    npz = out if out.suffix == ".npz" else out.with_name(out.name + ".npz")
    npz.parent.mkdir(parents=True, exist_ok=True)
    with open(npz, "wb") as f:  # a file object: np.savez would otherwise add its own suffix
        np.savez(f, **arrays)
    meta_path = npz.with_suffix(".json")
    meta_path.write_text(json.dumps(entry, indent=2) + "\n")
    pngs = {**_png_meta(entry["meta"], "meta"), **_png_arrays(arrays)}
    written, labelled = [], []
    for name, data in sorted(pngs.items()):
        p = npz.with_name(f"{npz.stem}_{name}.png")
        p.write_bytes(data)  # as stored, byte for byte
        written.append(str(p))
        pic = _labelled_png(data, entry, name)
        if pic is not None:  # and one a reader can place: what it is a picture of, under it
            q = npz.with_name(f"{npz.stem}_{name}.labelled.png")
            q.write_bytes(pic)
            labelled.append(str(q))
    result = {"via": acc.via, "id": entry["id"], "npz": str(npz), "json": str(meta_path), "png": written,
              "labelled_png": labelled,
              "arrays": {k: {"dtype": v.dtype.str, "shape": list(v.shape)} for k, v in arrays.items()}}
    if json_:
        print_json(result)
        return
    console.print(f"{entry['id']}: {len(arrays)} arrays -> {npz}; entry and meta -> {meta_path}"
                  + (f"; {len(written)} PNG: " + ", ".join(written) if written else "")
                  + (f" (and each labelled: {', '.join(Path(q).name for q in labelled)})" if labelled else ""),
                  highlight=False)


def _skill_class(name: str) -> Any:
    """The installed skill ``name``: its own entry point when it is named so (loading every skill imports them
    all, seconds for the writing skill's recogniser), else the one whose class says that name."""
    from importlib.metadata import entry_points

    from ..skills import ENTRY_POINT_GROUP, Skill, discover_skills

    for ep in entry_points(group=ENTRY_POINT_GROUP):
        if ep.name == name:
            try:
                cls = ep.load()
            except Exception:
                break
            if isinstance(cls, type) and issubclass(cls, Skill) and cls.name == name:
                return cls
            break
    return discover_skills().get(name)


def _skill_label(entry: dict[str, Any], label: str) -> str:
    """``label`` as the entry's skill names it (a word of its lexicon, "six", becomes its entry, "6"), or a
    one-line refusal (exit 2) listing what the skill knows. An entry of no installed skill takes any label."""
    skill = entry.get("skill")
    cls = _skill_class(skill) if skill else None
    objects = (cls.lexicon.get("object") or {}) if cls is not None else {}
    if not objects:
        return label
    if label in objects:
        return label
    for canon, words in objects.items():
        if label.lower() in (w.lower() for w in words):
            return canon
    fail(f"{label!r} is not something skill {skill!r} knows: its labels are {', '.join(objects)} "
         f"(or their words, e.g. {next(iter(objects.values()))[0]!r})", 2)


@memory_app.command("relabel")
def relabel_cmd(
    entry_id: Annotated[str, typer.Argument(metavar="ID", help="Entry id, e.g. ep-000042")],
    label: Annotated[str, typer.Argument(help="The new label, e.g. 6")],
    config: ConfigOpt = None,
    json_: JsonOpt = False,
) -> None:
    """Correct an entry's label (the old one is kept in meta.label_history); status becomes 'labelled'."""
    if not label.strip():
        fail("LABEL must be a non-empty string", 2)
    cfg = get_config(config)
    with open_ltm(cfg, write=True) as acc:
        _say_via(acc, json_)
        try:
            old, _ = acc.get(entry_id, arrays=False)
        except (LookupError, RuntimeError) as exc:
            fail(_cli_hint(str(exc)))
        label = _skill_label(old, label)
        try:
            entry = acc.relabel(entry_id, label)
        except (LookupError, RuntimeError) as exc:
            fail(_cli_hint(str(exc)))
            return
    if json_:
        print_json({"via": acc.via, "old_label": old["label"], **entry})
        return
    console.print(f"{entry['id']}: label {old['label']!r} -> {entry['label']!r} (via {acc.via})", highlight=False)


@memory_app.command("rm")
def rm_cmd(
    entry_id: Annotated[str, typer.Argument(metavar="ID", help="Entry id, e.g. ep-000042")],
    yes: Annotated[bool, typer.Option("--yes", "-y", help="Do not ask (asked only on a terminal)")] = False,
    config: ConfigOpt = None,
    json_: JsonOpt = False,
) -> None:
    """Delete an entry and its arrays; entries derived from it keep existing, with parent = none."""
    if not yes and not sys.stdin.isatty():
        fail(f"isac memory rm deletes {entry_id} for good: with no terminal to ask on, say --yes", 2)
    cfg = get_config(config)
    with open_ltm(cfg, write=True) as acc:
        _say_via(acc, json_)
        try:
            entry, _ = acc.get(entry_id, arrays=False)
            if not yes:
                typer.confirm(f"delete {entry_id} ({entry['memory']} {entry['kind']}, label {entry['label']!r})?",
                              abort=True)
            acc.delete(entry_id)
        except (LookupError, RuntimeError) as exc:
            fail(_cli_hint(str(exc)))
            return
    if json_:
        print_json({"via": acc.via, "id": entry_id, "removed": True})
        return
    console.print(f"{entry_id}: removed (via {acc.via})", highlight=False)


# --------------------------------------------------------------------------------------------------
# isac skills
# --------------------------------------------------------------------------------------------------
def _schema_fields(schema: dict[str, Any] | None) -> str:
    if not schema:
        return "-"
    props = schema.get("properties", {})
    required = set(schema.get("required", []))

    def typ(p: dict[str, Any]) -> str:
        if "type" in p:
            return str(p["type"])
        if "anyOf" in p:
            return "|".join(typ(x) for x in p["anyOf"])
        if "$ref" in p:
            return p["$ref"].rsplit("/", 1)[-1]
        return "?"

    return ", ".join(f"{k}: {typ(v)}" + ("" if k in required else "?") for k, v in props.items())


def skills_cmd(json_: JsonOpt = False) -> None:
    """Every installed skill (entry points 'isac_arch.skills'): lexicon, episode kinds, model schema."""
    from ..skills import discover_skills

    skills = discover_skills()
    described = []
    for name, cls in sorted(skills.items()):
        try:
            d = cls.describe()
        except Exception as exc:  # a broken schema must not hide the other skills
            d = {"name": name, "version": getattr(cls, "version", "?"), "description": "",
                 "lexicon": {}, "episode_kinds": [], "model_schema": None, "error": str(exc)}
        d["module"] = cls.__module__
        described.append(d)
    if json_:
        print_json(described)
        return
    if not described:
        console.print("no skills installed (entry-point group 'isac_arch.skills')")
        return
    t = Table(title=f"{len(described)} installed skills")
    for col in ("skill", "version", "description", "lexicon", "episode kinds", "model schema"):
        t.add_column(col)
    for d in described:
        lex = "\n".join(f"{cat}: " + "; ".join(f"{canon} ({', '.join(words)})" for canon, words in entries.items())
                        for cat, entries in d["lexicon"].items())
        t.add_row(d["name"], d["version"], d["description"] + (f"\n[red]{d['error']}[/]" if "error" in d else ""),
                  lex or "-", ", ".join(d["episode_kinds"]) or "-", _schema_fields(d["model_schema"]))
    console.print(t)
