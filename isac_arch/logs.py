"""One log file per process of the group, rotated, and the merged view of them all (``isac logs``).

Each agent and the supervisor write their own ``<data_dir>/logs/<name>.log`` (one process writes each file, so
rotation needs no lock between processes), besides the stream they always had (a detached group's
``group.log``, or the terminal). Records start with their time, so the merged view is the files' records
sorted by it; a record's continuation lines (a traceback) stay with it.
"""

from __future__ import annotations

import logging
import logging.handlers
import re
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Iterable, Iterator

from .config import Config

__all__ = ["MAX_BYTES", "BACKUPS", "add_file_log", "log_dir", "log_files", "records", "merged", "follow",
           "for_request", "last_request", "setup_process_logging", "tag_thread"]

#: a file is rotated past this size, keeping this many old ones (``name.log.1`` ... ``name.log.3``)
MAX_BYTES = 5 << 20
BACKUPS = 3

_STAMP = re.compile(r"^\d{4}-\d\d-\d\d \d\d:\d\d:\d\d,\d{3} ")


def log_dir(cfg: Config) -> Path:
    return cfg.data_path("logs")


def add_file_log(cfg: Config, name: str) -> logging.Handler | None:
    """Add ``<data_dir>/logs/<name>.log`` (rotated) to the root logger, in the group's record format."""
    try:
        d = log_dir(cfg)
        d.mkdir(parents=True, exist_ok=True)
        h = logging.handlers.RotatingFileHandler(d / f"{name}.log", maxBytes=MAX_BYTES, backupCount=BACKUPS,
                                                 encoding="utf-8")
    except OSError as exc:  # a read-only data dir: the stream log still has everything
        logging.getLogger("isac.logs").warning("no log file for %s: %s", name, exc)
        return None
    h.setFormatter(logging.Formatter(f"%(asctime)s %(levelname)s [{name}] %(name)s: %(message)s"))
    logging.getLogger().addHandler(h)
    return h


#: thread id -> the agent it runs, in a process of several agents (set by each agent's thread)
_THREAD_AGENT: dict[int, str] = {}


def tag_thread(agent: str | None) -> None:
    """Records logged from the calling thread are the agent's (``None``: the process's own)."""
    if agent is None:
        _THREAD_AGENT.pop(threading.get_ident(), None)
    else:
        _THREAD_AGENT[threading.get_ident()] = agent


class _Tag(logging.Filter):
    """Gives a record its ``agent``: its thread's, else the one its logger is named for (``isac.<agent>``), else
    the process's; with ``only``, passes the records of that agent alone (its file)."""

    def __init__(self, agents: list[str], default: str, only: str | None = None):
        super().__init__()
        self.agents = set(agents)
        self.default = default
        self.only = only

    def filter(self, record: logging.LogRecord) -> bool:
        agent = getattr(record, "agent", None)
        if agent is None:
            agent = _THREAD_AGENT.get(record.thread or 0)
            if agent is None and record.name.startswith("isac."):
                head = record.name[5:].split(".", 1)[0]
                agent = head if head in self.agents else None
            record.agent = agent = agent or self.default
        return self.only is None or agent == self.only


def setup_process_logging(cfg: Config, process: str, agents: list[str]) -> None:
    """Logging of a spawned process running ``agents``: one stream (the group's), and each agent's own rotated
    file (``<name>.log``, for ``isac logs AGENT``), every record tagged ``[agent]``. Records of no agent (a
    thread of no agent's) go to the process's file: the agent's own when it runs alone, else ``<process>.log``."""
    fmt = logging.Formatter("%(asctime)s %(levelname)s [%(agent)s] %(name)s: %(message)s")
    default = agents[0] if len(agents) == 1 else process
    root = logging.getLogger()
    for h in list(root.handlers):
        root.removeHandler(h)
    root.setLevel(getattr(logging, cfg.log_level))
    stream = logging.StreamHandler(sys.stderr)
    stream.setFormatter(fmt)
    stream.addFilter(_Tag(agents, default))
    root.addHandler(stream)
    for name in dict.fromkeys([*agents, default]):
        h = add_file_log(cfg, name)
        if h is not None:
            h.setFormatter(fmt)
            h.addFilter(_Tag(agents, default, only=name))


def log_files(cfg: Config) -> dict[str, Path]:
    """name -> its current log file, for every process that wrote one (the merged ``group.log`` aside)."""
    d = log_dir(cfg)
    if not d.is_dir():
        return {}
    return {p.stem: p for p in sorted(d.glob("*.log")) if p.name != "group.log"}


@dataclass
class Record:
    stamp: str
    name: str
    text: str  # the record's lines, joined with newlines


def records(path: Path, name: str) -> list[Record]:
    """The records of one process's log, oldest first, its rotated files included."""
    out: list[Record] = []
    for p in [path.with_name(f"{path.name}.{i}") for i in range(BACKUPS, 0, -1)] + [path]:
        try:
            text = p.read_text(encoding="utf-8", errors="replace")
        except OSError:
            continue
        for line in text.splitlines():
            if _STAMP.match(line) or not out:
                out.append(Record(line[:23], name, line))
            else:
                out[-1].text += "\n" + line
    return out


def merged(files: dict[str, Path]) -> list[Record]:
    """Every record of ``files``, in time order (stable: equal times keep their file's order)."""
    allr = [r for name, p in files.items() for r in records(p, name)]
    return sorted(allr, key=lambda r: r.stamp)


#: how an agent's line of work names the command it is for (``Agent.log_work``): ``[req ID]``
_REQ = re.compile(r"\[req ([^\]\s]+)\]")


def for_request(recs: "Iterable[Record] | Iterable[str]", request_id: str) -> "list[Record] | Iterator[str]":
    """The records (or, followed, the lines) of the work done for one command: those tagged ``[req ID]``. A
    followed record's continuation lines (a traceback) come with it."""
    tag = f"[req {request_id}]"
    if isinstance(recs, list):
        return [r for r in recs if tag in r.text.split("\n", 1)[0]]
    return _lines_for(recs, tag)


def _lines_for(lines: "Iterable[str]", tag: str) -> Iterator[str]:
    keep = False
    for line in lines:
        if _STAMP.match(line):
            keep = tag in line
        if keep:
            yield line


def last_request(recs: list[Record]) -> str | None:
    """The id of the latest command whose work is logged (``isac logs --req last``)."""
    for r in reversed(recs):
        m = _REQ.search(r.text.split("\n", 1)[0])
        if m and m.group(1) != "-":
            return m.group(1)
    return None


def follow(files: dict[str, Path], *, poll_s: float = 0.25, stop: "callable | None" = None) -> Iterator[str]:
    """Lines appended to ``files`` from now on, as they come; a rotated file is followed into its new one."""
    pos: dict[str, tuple[int, int]] = {}
    for name, p in files.items():
        try:
            st = p.stat()
            pos[name] = (st.st_ino, st.st_size)
        except OSError:
            pos[name] = (0, 0)
    partial: dict[str, str] = {}
    while stop is None or not stop():
        for name, p in files.items():
            try:
                st = p.stat()
            except OSError:
                continue
            ino, off = pos[name]
            if st.st_ino != ino or st.st_size < off:  # rotated, or a new file: read it from its start
                off = 0
            if st.st_size > off:
                with open(p, "rb") as fh:
                    fh.seek(off)
                    chunk = fh.read(st.st_size - off)
                off += len(chunk)
                text = partial.pop(name, "") + chunk.decode("utf-8", "replace")
                lines = text.split("\n")
                if lines[-1]:
                    partial[name] = lines[-1]
                yield from lines[:-1]
            pos[name] = (st.st_ino, off)
        time.sleep(poll_s)
