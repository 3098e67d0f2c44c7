"""Write docs/transcript.md: every verb of issue 15 run on a real group, with what it printed.

    .venv/bin/python docs/transcript.py          # about two minutes on 2 cores

It works in a fresh temporary folder (its own port, data dir and registry of running groups), at 80 columns,
and stops the group at the end. Nothing in the transcript is edited by hand: run it again to refresh it.
"""

from __future__ import annotations

import os
import shlex
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
ISAC = [sys.executable, "-m", "isac_arch.cli.main"]


def main() -> None:
    from isac_arch.bench.blackboard import free_port

    tmp = Path(tempfile.mkdtemp(prefix="isac-transcript-"))
    work, elsewhere = tmp / "robot", tmp / "elsewhere"
    work.mkdir()
    elsewhere.mkdir()
    port = free_port()
    bin_dir = tmp / "bin"  # `isac` as typed, whichever interpreter runs this script
    bin_dir.mkdir()
    (bin_dir / "isac").write_text(f"#!/bin/sh\nexec {shlex.join(ISAC)} \"$@\"\n")
    (bin_dir / "isac").chmod(0o755)
    env = {**os.environ, "COLUMNS": "80", "ISAC_RUN_DIR": str(tmp / "run"), "TERM": "dumb",
           "PATH": f"{bin_dir}{os.pathsep}{os.environ.get('PATH', '')}"}
    out: list[str] = []

    def run(cmd: str, *, cwd: Path = work, show: str | None = None, head: int | None = None,
            note: str = "") -> subprocess.CompletedProcess:
        t0 = time.perf_counter()
        r = subprocess.run(["bash", "-c", cmd], cwd=cwd, env=env, capture_output=True, text=True, timeout=300,
                           stdin=subprocess.DEVNULL)
        dt = time.perf_counter() - t0
        text = (r.stdout + r.stderr).rstrip("\n").replace(str(tmp), "/tmp/demo")
        lines = text.splitlines()
        if head is not None and len(lines) > head:
            lines = lines[:head] + [f"... ({len(lines) - head} more lines)"]
        where = "" if cwd == work else f"  # from {cwd.name}/"
        out.append(f"$ {show or cmd}{where}")
        out.extend(lines)
        out.append(f"[exit {r.returncode}, {dt:.2f} s]" + (f"  {note}" if note else ""))
        out.append("")
        return r

    def section(title: str, text: str = "") -> None:
        out.append("```")
        out.append("")
        out.append(f"## {title}")
        out.append("")
        if text:
            out.append(text)
            out.append("")
        out.append("```console")

    load0 = Path("/proc/loadavg").read_text().split()[0]
    try:
        out += ["# isac on a running group: a transcript", "",
                "Written by `docs/transcript.py` (do not edit by hand): each command as typed, what it printed "
                "(80 columns, piped), its exit status and how long it took on this 2-core machine. The group runs "
                f"from `robot/` on port {port} (`--port`); the registry of running groups is the run's own.", ""]
        out.append("```console")
        run("isac --version")
        run(f"isac up --detach --timeout 180 --port {port}", show=f"isac up --detach --port {port}")
        section("ps, logs, process titles", "`ps` fits 80 columns; `--wide` adds the declared keys, `--json` all.")
        run(f"isac ps --port {port}")
        run(f"isac ps --wide --port {port}", head=14)
        run(f"isac ps --json --port {port} | head -12")
        run("ps -eo pid,args | grep 'isac:' | grep -v grep", show="ps -eo pid,args | grep isac:")
        run("isac logs encoder -n 3", cwd=elsewhere, show="isac logs encoder -n 3",
            note="found from another folder: the supervisor registered where its data are")
        run(f"isac logs -n 6 --port {port}")
        section("topics, watch", "Live keys with their publishers, rate and bandwidth (`ros2 topic list/hz/bw`); "
                "`watch --json` is JSON Lines.")
        run(f"isac topics --port {port}")
        run(f"isac watch sensor/force --count 2 --json --port {port}")
        section("call, graph", "Any query operation, its arguments checked against the operation's model before "
                "anything is sent (`ros2 service call`); agents and keys as a graph (`rqt_graph`).")
        run(f"isac call goal parse '{{\"text\": \"write six\"}}' --port {port}")
        run(f"isac call ltm count --port {port}")
        run(f"isac call actuator teach '{{\"item\": 6}}' --port {port}")
        run(f"isac call executive --list --port {port} | head -12")
        run(f"isac graph --port {port} | head -8")
        run(f"isac graph --out graph.png --port {port}")
        section("record, teach, replay", "A teaching session recorded to MCAP (one channel per key, JSON schema); "
                "a replay into the running group skips what its live agents say themselves.")
        rec = subprocess.Popen(ISAC + ["record", "teach.mcap", "--port", str(port)], cwd=work, env=env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        first = rec.stdout.readline().rstrip()
        out.append(f"$ isac record teach.mcap --port {port} &")
        out.append(first.replace(str(tmp), "/tmp/demo"))
        out.append("")
        run(f"isac teach wave --port {port}")
        rec.send_signal(signal.SIGINT)
        rest = rec.communicate(timeout=60)[0].rstrip().replace(str(tmp), "/tmp/demo")
        out.append("$ kill -INT %1")
        out.extend(rest.splitlines())
        out.append(f"[exit {rec.returncode}]")
        out.append("")
        run("isac replay teach.mcap --info")
        run(f"isac replay teach.mcap --port {port}")
        run(f"isac memory ls --port {port}")
        run(f"isac say 'wave hello' --port {port}")
        run(f"isac logs -f -n 0 --port {port} & sleep 2; isac say 'wave hello' --port {port} >/dev/null; "
            "sleep 1; kill %1", show=f"isac logs -f -n 0 --port {port} &  # while: isac say 'wave hello'")
        section("Bad input: one line, exit 2, nothing sent", "")
        run("isac teach 6 --at abc")
        run("isac say ''")
        run("isac watch 'bad key//'")
        run(f"isac page save /nonexistent/dir/p.png --port {port}")
        run(f"isac memory relabel proc-000001 banana --port {port}")
        run(f"isac memory rm proc-000001 --port {port}")
        run("isac --port abc ps")
        run("ISAC__SUPERVISOR__BACKOFF_MAX_S=-1 isac ps", show="ISAC__SUPERVISOR__BACKOFF_MAX_S=-1 isac ps")
        section("A port taken", "Said by `isac up` before anything starts, with the process that holds it.")
        run(f"isac up --detach --port {port}", cwd=elsewhere, show=f"isac up --detach --port {port}")
        section("down from any folder")
        run("isac down", cwd=elsewhere, show="isac down")
        section("No group", "Said at once (a TCP probe, not Zenoh's 5 s connect timeout), with what to do. The "
                "time is the whole command's, the interpreter's start and the imports included.")
        run(f"isac ps --port {port}")
        run(f"isac say 'write six' --port {port}")
        out.append("```")
        png = work / "graph.png"
        if png.exists():
            shutil.copy(png, HERE / "img" / "graph.png")
            out += ["", "`isac graph --out graph.png` (Graphviz when installed, else drawn with matplotlib):", "",
                    "![agents and keys](img/graph.png)"]
        load1 = Path("/proc/loadavg").read_text().split()[0]
        # the times are the machine's as much as the code's: say how busy it was
        out.insert(3, f"Load average (1 min) when the run began and ended: {load0} and {load1}, on "
                      f"{os.cpu_count()} cores; the times below are wall times under that load.")
        out.insert(4, "")
        (HERE / "transcript.md").write_text("\n".join(out) + "\n")
        print(f"wrote {HERE / 'transcript.md'}")
    finally:
        subprocess.run(ISAC + ["down", "--port", str(port)], cwd=work, env=env, capture_output=True, timeout=120)
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
