"""``isac graph``: the group as ``rqt_graph`` shows a ROS 2 graph, drawn agent -> key -> agent, the agents
grouped by the loop of the architecture they run in (reactive, routine, deliberative, memory).

Three forms of one graph (:func:`graph_of`): a layered text layout (``isac graph``: readable in any terminal,
no tool needed), Graphviz DOT (``--dot``, or ``--out FILE.dot``), and a picture drawn by Graphviz's ``dot``
(``--out FILE.png`` or ``.svg``; Debian's ``graphviz`` package), whose layout is Graphviz's, not ours.

What is left out unless ``--all``: every agent's own ``cmd/control/<agent>`` (one edge per agent to one key
says nothing), ``error/<agent>`` (no agent reads it: the CLI does), and the keys no agent of the group reads
or serves (``ltm.changed``, ...: notifications for whoever watches).
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Optional

import typer

from .. import keys as K
from ..config import Config
from .common import ConfigOpt, check_out_file, client_endpoints, connected, console, fail, get_config, reachable

__all__ = ["graph_cmd", "agent_declarations", "graph_of", "render_dot", "render_text", "draw", "LOOPS"]

#: the loop each of the core's agents runs in, by its class: the panels of the graph, in this order
LOOPS: dict[str, tuple[str, ...]] = {
    "reactive": ("ActuatorAgent", "EncoderAgent"),
    "routine": ("RoutineLoopAgent",),
    "deliberative": ("SpeechAgent", "GoalAgent", "CentralExecutiveAgent", "InternalRehearsalAgent"),
    "memory": ("LongTermMemoryAgent", "ShortTermMemoryAgent", "WorkingMemoryAgent"),
}
_LOOP_LABEL = {"reactive": "reactive loop: the arm and its senses", "routine": "routine loop: tracking a plan",
               "deliberative": "deliberative loop: commands, plans, rehearsal", "memory": "memory",
               "other": "other agents"}
_LOOP_COLOR = {"reactive": "#fbeee6", "routine": "#fdf7e1", "deliberative": "#e9f1fb", "memory": "#eaf6ea",
               "other": "#f2f2f2"}
#: a key of more publishers and readers than this is a shared one (drawn grey)
_SHARED = 4
#: keys every agent declares alike: an edge from each says nothing (``--all`` shows them)
_EVERYONE = ("cmd.control", "error")


@dataclass
class Graph:
    """Agents (by loop) and keys, and who writes, reads, calls and serves each key."""

    robot: str
    loops: dict[str, list[str]]  # loop -> its agents, in the config's order
    alive: dict[str, bool | None]
    publishers: dict[str, list[str]] = field(default_factory=dict)  # pub/sub key -> agents that publish it
    readers: dict[str, list[str]] = field(default_factory=dict)
    callers: dict[str, list[str]] = field(default_factory=dict)  # query key -> agents that call it
    servers: dict[str, list[str]] = field(default_factory=dict)

    @property
    def keys(self) -> list[str]:
        return sorted({*self.publishers, *self.readers, *self.callers, *self.servers})

    def home(self, key: str) -> str | None:
        """The loop a key is drawn in: its server's (a query), its one publisher's, else none (between)."""
        owners = self.servers.get(key) or self.publishers.get(key) or []
        loops = {self.loop_of(a) for a in owners}
        return loops.pop() if len(loops) == 1 else None

    def loop_of(self, agent: str) -> str:
        return next(loop for loop, agents in self.loops.items() if agent in agents)


def agent_declarations(cfg: Config) -> tuple[str, list[dict[str, Any]]]:
    """Where the graph comes from and every agent's declared keys: the running group's (``group.query ps``,
    every host's supervisor) when one answers, else the config's classes."""
    if reachable(client_endpoints(cfg), 0.3):
        with connected(cfg) as bb:
            replies = [r.data for r in bb.request_all(bb.key("group.query"), "ps", timeout=3.0) if r.ok and r.data]
        if replies:
            return "the running group", [a for s in replies for a in s["agents"]]
    from ..agent import declared_keys, load_agent_class

    out = []
    for name, acfg in cfg.enabled_agents().items():
        try:
            out.append({"name": name, "alive": None, **declared_keys(load_agent_class(acfg.module))})
        except (ImportError, TypeError) as exc:
            fail(str(exc), 2)
    return "the config", out


def graph_of(cfg: Config, agents: list[dict[str, Any]], *, everything: bool = False) -> Graph:
    """The graph of ``agents`` (their declared keys), each in its loop (by its class, from ``cfg``)."""
    classes = {n: a.module.rpartition(":")[2] for n, a in cfg.agents.items()}
    loops: dict[str, list[str]] = {loop: [] for loop in [*LOOPS, "other"]}
    seen: set[str] = set()
    g = Graph(cfg.robot, loops, {})
    for a in agents:
        name = a["name"]
        if name in seen:  # an agent several supervisors run: one node
            continue
        seen.add(name)
        loop = next((lp for lp, cls in LOOPS.items() if classes.get(name) in cls), "other")
        loops[loop].append(name)
        g.alive[name] = a.get("alive")
        for k in a["reads"]:
            g.readers.setdefault(k, []).append(name)
        for k in a["writes"]:  # a key of writes that is a query is one the agent calls
            (g.callers if K.is_query(k) else g.publishers).setdefault(k, []).append(name)
        for k in a["serves"]:
            g.servers.setdefault(k, []).append(name)
    if not everything:
        for k in list(g.keys):
            if k in _EVERYONE or not (g.readers.get(k) or g.servers.get(k)):
                for table in (g.publishers, g.readers, g.callers, g.servers):
                    table.pop(k, None)
    g.loops = {lp: names for lp, names in loops.items() if names}
    return g


def _q(s: str) -> str:
    return '"' + s.replace('"', r'\"') + '"'


def render_dot(g: Graph) -> str:
    """The graph as Graphviz DOT: a cluster per loop holding its agents (boxes) and the keys they own (a query
    key with its server, a stream with its one publisher; ellipses, queries as diamonds); an arrow from an
    agent to each key it publishes, from a key to each agent that reads it; a query's callers reach it
    dashed, its server is reached bold."""
    legend = (f"isac/{g.robot}: an arrow from an agent to each key it publishes, from a key to each agent that "
              "reads it; dashed: calls a query; bold red: serves it; grey: a key many share")
    lines = [f"digraph {_q('isac/' + g.robot)} {{", "  rankdir=TB; newrank=true; nodesep=0.3; ranksep=0.5;",
             f'  label={_q(legend)}; labelloc=b; fontname="Helvetica"; fontsize=10;',
             '  node [fontname="Helvetica", fontsize=11]; edge [color="#555555", arrowsize=0.7];']
    homes = {k: g.home(k) for k in g.keys}

    def key_node(k: str) -> str:
        query = K.is_query(k)
        return (f'{_q("key:" + k)} [label={_q(K.spelling(k))}, shape={"diamond" if query else "ellipse"}, '
                f'fontsize=9, style=filled, fillcolor="white"];')

    for loop, names in g.loops.items():
        lines += [f"  subgraph cluster_{loop} {{", f"    label={_q(_LOOP_LABEL[loop])}; labeljust=l; labelloc=t; "
                  f'style="rounded,filled"; fillcolor="{_LOOP_COLOR[loop]}"; color="#999999"; fontsize=12;']
        for name in names:
            color = {True: "#c9ecc9", False: "#f4c6c6"}.get(g.alive.get(name), "#ffffff")
            lines.append(f'    {_q(name)} [shape=box, style="rounded,filled", fillcolor="{color}", penwidth=1.4];')
        lines += [f"    {key_node(k)}" for k in g.keys if homes[k] == loop]
        lines.append("  }")
    lines += [f"  {key_node(k)}" for k in g.keys if homes[k] is None]
    for k in g.keys:
        key = _q("key:" + k)
        # a key many publish and read (event/*): its arrows in grey, under the ones that tell the loops apart
        shared = ' [color="#b0b0b0"]' if len(g.publishers.get(k, [])) + len(g.readers.get(k, [])) > _SHARED else ""
        lines += [f"  {_q(a)} -> {key}{shared};" for a in g.publishers.get(k, [])]
        lines += [f"  {key} -> {_q(a)}{shared};" for a in g.readers.get(k, [])]
        lines += [f"  {_q(a)} -> {key} [style=dashed];" for a in g.callers.get(k, [])]
        lines += [f'  {key} -> {_q(a)} [style=bold, color="#aa3333"];' for a in g.servers.get(k, [])]
    lines.append("}")
    return "\n".join(lines) + "\n"


def render_text(g: Graph) -> str:
    """The graph laid out in text, a layer per loop: each agent, then each key it publishes with who reads
    it (``->``), each query it serves with who calls it (``<=``), what it reads from outside the group."""
    out = []
    inside = {a for names in g.loops.values() for a in names}
    for loop, names in g.loops.items():
        out.append(f"{_LOOP_LABEL[loop]}")
        for name in names:
            state = {True: "", False: " (down)"}.get(g.alive.get(name), "")
            out.append(f"  {name}{state}")
            for k in g.keys:
                if name in g.publishers.get(k, []):
                    readers = ", ".join(g.readers.get(k, [])) or "no agent (the CLI)"
                    out.append(f"    -> {K.spelling(k):22s} -> {readers}")
                if name in g.servers.get(k, []):
                    callers = ", ".join(g.callers.get(k, [])) or "the CLI"
                    out.append(f"    <= {K.spelling(k):22s} <= {callers}")
                if name in g.readers.get(k, []) and not (set(g.publishers.get(k, [])) & inside):
                    out.append(f"    <- {K.spelling(k):22s} <- outside the group (the CLI, a recording)")
    out.append("(-> publishes, read by; <= serves the queries of; <- reads)")
    return "\n".join(out) + "\n"


def draw(dot: str, out: Path) -> list[str]:
    """Draw ``dot`` to ``out`` (its suffix: png or svg) with Graphviz's ``dot``; the names of the nodes it
    drew (from the same layout, ``-Tplain``). Raises FileNotFoundError without Graphviz."""
    exe = shutil.which("dot")
    if exe is None:
        raise FileNotFoundError("dot")
    plain = out.with_name(out.name + ".plain")
    try:
        subprocess.run([exe, f"-T{out.suffix[1:]}", "-o", str(out), "-Tplain", "-o", str(plain)], input=dot.encode(),
                       check=True, timeout=60, capture_output=True)
        rows = plain.read_text().splitlines()
    finally:
        plain.unlink(missing_ok=True)
    return [_unquote(r.split(" ", 2)[1]) for r in rows if r.startswith("node ")]


def _unquote(s: str) -> str:
    return s[1:-1] if len(s) > 1 and s[0] == s[-1] == '"' else s


def graph_cmd(
    out: Annotated[Optional[Path], typer.Option("--out", "-o", help="Write FILE.dot, or draw FILE.png / FILE.svg "
                                                                    "(with Graphviz's dot)")] = None,
    dot: Annotated[bool, typer.Option("--dot", help="Print Graphviz DOT instead of the text layout")] = False,
    all_: Annotated[bool, typer.Option("--all", help="Also the keys every agent has (cmd/control, error) and "
                                                     "those no agent reads")] = False,
    config: ConfigOpt = None,
) -> None:
    """Agents and keys as a graph (``rqt_graph``), agent -> key -> agent, grouped by loop: a text layout, DOT
    (--dot), or a picture drawn by Graphviz (--out FILE.png)."""
    if out is not None:
        if out.suffix not in (".dot", ".gv", ".png", ".svg"):
            fail(f"--out wants a .dot, .png or .svg file, got {out}", 2)
        check_out_file(out, "the graph")  # where it goes first: a wrong folder is wrong with or without dot
        if out.suffix in (".png", ".svg") and shutil.which("dot") is None:
            fail(f"drawing {out.name} needs Graphviz's dot, not installed here (Debian: apt-get install graphviz); "
                 "--out FILE.dot writes the graph without it, and `isac graph` prints it as text", 2)
    cfg = get_config(config)
    source, agents = agent_declarations(cfg)
    g = graph_of(cfg, agents, everything=all_)
    if out is None:
        sys.stdout.write(render_dot(g) if dot else render_text(g))
        return
    if out.suffix in (".png", ".svg"):
        try:
            drawn = draw(render_dot(g), out)
        except subprocess.CalledProcessError as exc:
            fail(f"Graphviz's dot could not draw {out}: {exc.stderr.decode(errors='replace').strip()[:300]}")
        n = len([a for names in g.loops.values() for a in names if a in drawn])
    else:
        out.write_text(render_dot(g))
        n = sum(len(names) for names in g.loops.values())
    console.print(f"wrote {out}: {n} agents and {len(g.keys)} keys, from {source}", highlight=False)
