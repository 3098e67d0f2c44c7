"""``isac record FILE.mcap [KEYS...]`` and ``isac replay FILE.mcap``: the blackboard's traffic in MCAP files
(``ros2 bag record`` / ``ros2 bag play``). See :mod:`isac_arch.record`."""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import Annotated, Optional

import typer

from .common import (ConfigOpt, JsonOpt, check_out_file, checked_keyexpr, connected, console, err_console, fail,
                     get_config, print_json, stop_on_signals)

__all__ = ["record_cmd", "replay_cmd"]


def record_cmd(
    file: Annotated[Path, typer.Argument(help="The .mcap file to write")],
    keys: Annotated[Optional[list[str]], typer.Argument(help="Key expressions, relative to isac/<robot>/ "
                                                             "(default: every key, **)")] = None,
    duration: Annotated[float, typer.Option("--duration", "-d", help="Stop after this many seconds (0: at "
                                                                     "Ctrl-C or SIGTERM)")] = 0.0,
    config: ConfigOpt = None,
    json_: JsonOpt = False,
) -> None:
    """Record blackboard traffic to MCAP: one channel per key with its JSON schema (opens in Foxglove)."""
    from ..record import Recorder

    if file.suffix != ".mcap":
        fail(f"{file}: the recording is an MCAP file, give it the .mcap suffix", 2)
    if duration < 0:
        fail(f"--duration must be >= 0 seconds (0: until Ctrl-C); got {duration}", 2)
    check_out_file(file, "the recording")
    cfg = get_config(config)
    exprs = [checked_keyexpr(cfg, k) for k in (keys or ["**"])]
    stop = stop_on_signals()
    with connected(cfg, source="cli-record") as bb:
        rec = Recorder(bb, file, exprs).start()
        time.sleep(0.2)  # the subscriptions reach the router before we say we record
        err_console.print(f"recording {', '.join(exprs)} to {file}" +
                          (f" for {duration:g} s" if duration else " (Ctrl-C to stop)"), highlight=False)
        stop.wait(duration or None)
        out = rec.stop(robot=cfg.robot)
    if json_:
        print_json(out)
        return
    console.print(f"recorded {out['messages']:,} messages on {len(out['keys'])} keys in {out['seconds']:.1f} s to "
                  f"{file} ({out['file_bytes'] / 1e6:.2f} MB); lost {out['lost']}"
                  + (f", {out['invalid']} invalid not recorded" if out["invalid"] else ""), highlight=False)


def replay_cmd(
    file: Annotated[Path, typer.Argument(help="An .mcap file written by isac record")],
    rate: Annotated[float, typer.Option(help="Speed: 2 plays twice as fast")] = 1.0,
    loop: Annotated[bool, typer.Option("--loop", help="Start again at the end, until Ctrl-C")] = False,
    commands: Annotated[bool, typer.Option("--commands", help="Also send cmd/** (setpoints and controls: they "
                                                              "move the arm)")] = False,
    info: Annotated[bool, typer.Option("--info", help="Only describe the file: its keys, schemas, counts")] = False,
    config: ConfigOpt = None,
    json_: JsonOpt = False,
) -> None:
    """Publish a recording on the blackboard, spaced as recorded; what a live agent of the group says itself
    is skipped (it is saying it now), and cmd/** unless --commands. Needs the group's credential."""
    from ..credential import GROUP_USER, CredentialError, as_user
    from ..record import ReplayError, read_summary, replay

    if not file.is_file():
        fail(f"no recording at {file}", 2)
    if not rate > 0:
        fail(f"--rate must be > 0; got {rate}", 2)
    try:
        summary = read_summary(file)
    except ReplayError as exc:
        fail(str(exc), 2)
    except Exception as exc:  # not MCAP at all
        fail(f"{file} is not an MCAP recording ({type(exc).__name__}: {exc})", 2)
    if info:
        if json_:
            print_json(summary)
        else:
            console.print(f"{file}: {summary['messages']:,} messages over {summary['seconds']:.1f} s, robot "
                          f"{summary['metadata'].get('robot', '?')}", highlight=False)
            for c in summary["channels"]:
                console.print(f"  {c['key']:48s} {c['schema']:18s} {c['messages']:>8,}", highlight=False)
        return
    cfg = get_config(config)
    try:
        # replay speaks for the agents that are not there (sensor/**, event/**): only the group's own user may
        gcfg = as_user(cfg, GROUP_USER)
    except CredentialError as exc:
        fail(str(exc))
    stop = stop_on_signals()
    with connected(gcfg, source="cli-replay") as bb:
        replies = [r.data for r in bb.request_all(bb.key("group.query"), "ps", timeout=3.0) if r.ok and r.data]
        live = {a["name"] for s in replies for a in s["agents"] if a["alive"]} | ({"supervisor"} if replies else set())
        err_console.print(f"replaying {summary['messages']:,} messages of {file} at {rate:g}x"
                          + (f"; the live {', '.join(sorted(live))} say their own" if live else ""), highlight=False)
        try:
            st = replay(bb, file, robot=cfg.robot, live_sources=live, rate=rate, loop=loop, commands=commands,
                        stop=stop.is_set)
        except ReplayError as exc:
            fail(str(exc), 2)
        time.sleep(0.2)  # the router takes the last messages before the session closes
    out = {"published": st.published, "skipped_live": st.skipped_live, "skipped_commands": st.skipped_commands,
           "loops": st.loops}
    if json_:
        print_json(out)
        return
    skipped = sum(st.skipped_live.values())
    console.print(f"replayed {st.published:,} messages"
                  + (f"; skipped {skipped:,} of live agents ({json.dumps(st.skipped_live)})" if skipped else "")
                  + (f"; skipped {st.skipped_commands:,} on cmd/** (--commands sends them)" if st.skipped_commands
                     else ""), highlight=False)
