"""``isac view``: the running group in the browser, live; ``isac view FILE.mcap``: a recording, with a time slider.

Rerun's web viewer shows the arm in 3-D as the simulator has it, the work surface with the marks laid on it and
the plan's tool path, the joint angles and the tracking error, the agents, the commands and answers and the
topics' rates (:mod:`isac_arch.view`). It is served on loopback (``--bind`` to open it wider) behind a gate
that admits only the token this verb prints; the optional extra ``isac-arch[view]`` brings what it needs.
"""

from __future__ import annotations

import ipaddress
import os
import threading
from pathlib import Path
from typing import Annotated, Optional

import typer

from .common import ConfigOpt, connected, console, err_console, fail, get_config, stop_on_signals

__all__ = ["view_cmd", "bench_view_cmd"]

#: the environment variable that gives the view its token (else a new random one): not on the command line,
#: where every user of the machine could read it in the process list
TOKEN_ENV = "ISAC_VIEW_TOKEN"
MIN_TOKEN = 16


def _checked_bind(bind: str) -> str:
    try:
        ip = ipaddress.ip_address(bind)
    except ValueError:
        fail(f"--bind wants an IP address of this machine (127.0.0.1, the default; 0.0.0.0: every interface); "
             f"got {bind!r}", 2)
    if not ip.is_loopback:
        err_console.print(f"note: the view listens on {bind}: whoever reaches it there and has the token sees the "
                          "robot (plain HTTP: the token travels unencrypted)", highlight=False)
    return bind


def view_cmd(
    recording: Annotated[Optional[Path], typer.Argument(help="An MCAP recording (isac record) to play, with a time "
                                                             "slider; none: the running group, live")] = None,
    bind: Annotated[str, typer.Option("--bind", help="The address the view listens on (default loopback only)")]
    = "127.0.0.1",
    web_port: Annotated[int, typer.Option("--web-port", help="The view's TCP port (0: a free one)")] = 0,
    open_browser: Annotated[bool, typer.Option("--open", help="Open it in the default browser")] = False,
    config: ConfigOpt = None,
) -> None:
    """Watch the robot in the browser: the arm in 3-D, the work surface, joint angles, agents, commands (live, or
    a recording). Prints the URL to open, with its token; Ctrl-C stops it."""
    if not 0 <= web_port < 65536:
        fail(f"--web-port wants a TCP port from 1 to 65535 (0: a free one); got {web_port}", 2)
    if recording is not None:
        if recording.suffix != ".mcap":
            fail(f"{recording}: a recording is an MCAP file (.mcap, from `isac record`)", 2)
        if not recording.is_file():
            fail(f"no recording {recording}: the file does not exist", 2)
        try:  # its header, before anything is served
            from mcap.reader import make_reader

            with open(recording, "rb") as f:
                make_reader(f).get_header()
        except Exception as exc:
            fail(f"{recording} cannot be read as an MCAP recording: {exc}", 2)
    token = os.environ.get(TOKEN_ENV) or None
    if token is not None and len(token) < MIN_TOKEN:
        fail(f"${TOKEN_ENV} must be at least {MIN_TOKEN} characters (a guessable token is no gate); got "
             f"{len(token)}", 2)
    bind = _checked_bind(bind)
    cfg = get_config(config)
    try:
        from ..body import load_body
        from ..view import View, ViewError, feed_live, feed_recording
    except ImportError as exc:
        fail(f"the view needs its extra: pip install 'isac-arch[view]' ({exc})", 1)
    try:
        body = load_body(cfg.body)
    except Exception as exc:
        fail(f"the body {cfg.body!r} cannot be drawn: {exc}", 2)
    stop = stop_on_signals()
    if recording is not None:
        try:
            view = View(body, robot=cfg.robot, bind=bind, port=web_port, token=token, replay=True)
        except ViewError as exc:
            fail(str(exc))
        try:
            _announce(view.url, open_browser)
            try:
                counts = feed_recording(view, recording)
            except Exception as exc:
                fail(f"{recording} cannot be read as an MCAP recording: {exc}", 2)
            err_console.print(f"{recording}: {counts['messages']} messages on {counts['keys']} keys in the view"
                              + (f" ({counts['invalid']} not readable, left out)" if counts["invalid"] else "")
                              + "; Ctrl-C to stop", highlight=False)
            stop.wait()
        finally:
            view.close()
        return
    with connected(cfg, source="cli-view") as bb:
        try:
            view = View(body, robot=cfg.robot, bind=bind, port=web_port, token=token)
        except ViewError as exc:
            fail(str(exc))
        feeder = threading.Thread(target=feed_live, args=(view, bb, stop), name="view-feed", daemon=True)
        try:
            feeder.start()
            _announce(view.url, open_browser)
            err_console.print(f"live view of robot {cfg.robot!r}; Ctrl-C to stop", highlight=False)
            stop.wait()
        finally:
            stop.set()
            wake = getattr(view, "wake", None)
            if wake is not None:
                wake()
            feeder.join(timeout=5)
            view.close()


def _announce(url: str, open_browser: bool) -> None:
    # the URL alone on stdout's first line (a script reads it there), flushed at once
    console.print(url, highlight=False, markup=False, soft_wrap=True)
    console.file.flush()
    if open_browser:
        import webbrowser

        webbrowser.open(url)


def bench_view_cmd(
    json_: Annotated[bool, typer.Option("--json", help="Print machine-readable JSON")] = False,
    rounds: Annotated[int, typer.Option(help="Commands with the view off, then as many with it on")] = 4,
    teacher: Annotated[Optional[str], typer.Option(help="The teacher whose example task is given (default: the "
                                                        "first that has one); the marks' lag needs one whose work "
                                                        "leaves marks")] = None,
    browser_seconds: Annotated[float, typer.Option("--browser-seconds", help="How long headless Chromium watches "
                                                                             "the live view (0: no browser)")] = 60.0,
    check: Annotated[bool, typer.Option("--check", help="Exit 1, naming them, if any goal is missed")] = False,
) -> None:
    """The group with a live view and without it (command -> first setpoint, tracking, late setpoints), then
    Chromium on the live view: its frames a second, its time cursor, the marks' lag to their pixels."""
    from ..view._bench import bench_view, rows
    from .bench import report

    if rounds < 1:
        fail(f"--rounds must be >= 1, got {rounds}", 2)
    if browser_seconds < 0:
        fail(f"--browser-seconds must be >= 0, got {browser_seconds:g}", 2)
    r = bench_view(rounds=rounds, teacher=teacher, browser_s=browser_seconds)
    report("isac view: the group with the view on and off", r, rows(r), json_, check)
