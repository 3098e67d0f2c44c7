"""``isac``: launch the architecture, watch and talk to its blackboard, inspect its memory, benchmark it.

This module is the app: its global options (taken from anywhere on the line), the one-line errors, and the
verbs registered in the order ``isac --help`` lists them. The verbs live in modules of their own: ``group``
(up, down, ps, restart), ``bus`` (watch, inject, say), ``arm``, ``tools``, ``bag``, ``speech``, ``memory``,
``bench`` and ``docs``; what several of them share is in ``common``.

The app (:data:`app`, :func:`get_app`) is built at its first use, not when this module is imported: every
process multiprocessing *spawns* from ``python -m isac_arch.cli.main up`` or the ``isac`` script (each agent
of the group) runs its parent's main module again, as ``__mp_main__``, and an agent needs none of the CLI
(typer, rich, every verb's module, the skills' verbs): ~7 MB and ~0.2 s of CPU in each of them.
"""

import logging
import os
import sys
from pathlib import Path
from typing import Any

#: options every verb takes, wherever they stand on the line (a verb's own option of the same name wins)
GLOBAL_OPTIONS = {"--config": "config", "-c": "config", "--port": "port", "--robot": "robot", "--body": "body"}


def _leaf_options(root: "typer.main.click.Command", argv: list[str]) -> set[str]:
    """The option names the verb named by ``argv`` declares itself (walking the groups by their names)."""
    cmd = root
    for tok in argv:
        sub = getattr(cmd, "commands", {}).get(tok) if not tok.startswith("-") else None
        if sub is not None:
            cmd = sub
    if cmd is root:
        return set()
    return {o for p in cmd.params for o in getattr(p, "opts", [])}


def take_global_options(argv: list[str], root: "typer.main.click.Command") -> list[str]:
    """Set :data:`OPTIONS` from ``--config``/``-c``, ``--port``, ``--robot``, ``--body`` anywhere in ``argv``; the
    rest.

    Raises ValueError (said in one line, exit 2) for a missing or bad value.
    """
    from .common import OPTIONS

    owned = _leaf_options(root, argv)
    rest: list[str] = []
    it = iter(argv)
    for tok in it:
        name, eq, value = tok.partition("=") if tok.startswith("--") else (tok, "", "")
        if name not in GLOBAL_OPTIONS or name in owned or tok == "--":
            rest.append(tok)
            continue
        if not eq:
            value = next(it, None)
            if value is None or (value.startswith("-") and value != "-"):
                raise ValueError(f"{name} wants a value")
        field = GLOBAL_OPTIONS[name]
        if field == "port":
            if not value.isdigit() or not 0 < int(value) < 65536:
                raise ValueError(f"--port wants the group's TCP port, a number from 1 to 65535; got {value!r}")
            OPTIONS.port = int(value)
        elif field == "robot":
            OPTIONS.robot = value
        elif field == "body":
            OPTIONS.body = value
        else:
            OPTIONS.config = Path(value)
    return rest


#: the panels of ``isac --help``, in the order it shows them
RUN, TEACH, MEMORY, INSPECT, BENCH = ("Run the group", "Teach and command", "Memory", "Inspect", "Benchmarks")
#: the core's verbs, each in its panel of ``isac --help``, in the order listed there: verb -> (module of this
#: package, its command function, its panel, its line in ``isac --help``; ``isac VERB --help`` says the rest)
CORE_VERBS = {
    "up": ("group", "up_cmd", RUN, "Start the group (--detach: return once every agent is alive)."),
    "down": ("group", "down_cmd", RUN, "Stop a detached group, every agent in order."),
    "ps": ("group", "ps_cmd", RUN, "Every agent: state, pid, restarts, uptime (--wide: its keys)."),
    "restart": ("group", "restart_cmd", RUN, "Restart one agent now, a failed one too."),
    "export": ("hosts", "export_login_cmd", RUN, "Write a login (credential, TLS certificate) for another host."),
    "import": ("hosts", "import_login_cmd", RUN, "Take a login written by `isac export` on this host."),
    "reset": ("arm", "reset_cmd", RUN, "Clear an emergency stop: the arm takes setpoints again."),
    "teach": ("arm", "teach_cmd", TEACH, "Drag the arm along a demonstration; the robot learns what it was."),
    "say": ("bus", "say_cmd", TEACH, "Give a command as text (or --audio WAV) and print the answer."),
    "listen": ("speech", "listen_cmd", TEACH, "Hear spoken commands from the microphone or a WAV stream."),
    "skills": ("memory", "skills_cmd", MEMORY, "Every installed skill: lexicon, episode kinds, model schema."),
    "logs": ("tools", "logs_cmd", INSPECT, "The group's logs, merged (--req ID: one command's; -f: follow)."),
    "watch": ("bus", "watch_cmd", INSPECT, "Print blackboard traffic, decoded."),
    "topics": ("tools", "topics_cmd", INSPECT, "Live keys: publishers, rate, bandwidth."),
    "call": ("tools", "call_cmd", INSPECT, "Call an agent's query operation (--list: its operations)."),
    "graph": ("graph", "graph_cmd", INSPECT, "Agents and keys as a graph, grouped by loop (DOT or PNG)."),
    "inject": ("bus", "inject_cmd", INSPECT, "Publish one message, validated first."),
    "record": ("bag", "record_cmd", INSPECT, "Record blackboard traffic to MCAP."),
    "replay": ("bag", "replay_cmd", INSPECT, "Publish a recording on the blackboard, spaced as recorded."),
    "observe": ("arm", "observe_cmd", INSPECT, "What the actuator's observers (installed by skills) see."),
    "render": ("arm", "render_cmd", INSPECT, "Render the arm offscreen to a PNG."),
    "view": ("view", "view_cmd", INSPECT, "Watch the robot in the browser: live, or a recording with a time slider."),
    "bodies": ("bodies", "bodies_cmd", INSPECT, "Every installed body: joints, tool, surfaces, cameras."),
}
#: the groups of verbs: name -> (panel, line in ``isac --help``)
GROUPS = {"memory": (MEMORY, "Inspect and correct long-term memory."),
          "docs": (INSPECT, "Generate the documentation derived from the code."),
          "bench": (BENCH, "Benchmarks: each prints the figures of its goals (--check: exit 1 if one is missed).")}
#: the panel of a skill's verb that names none (``rich_help_panel`` on its function, or on its typer group)
SKILL_PANEL = TEACH

_APPS: dict[str | None, Any] = {}


def _verb_of(argv: list[str]) -> str | None:
    """The verb ``argv`` names (its first word past the global options), None when it asks for the app's own
    help, version or completion first."""
    it = iter(argv)
    for tok in it:
        if tok == "--" or tok in ("--help", "-h", "--version") or tok.endswith("-completion"):
            return None
        if tok in GLOBAL_OPTIONS:  # its value follows
            next(it, None)
        elif not tok.startswith("-"):
            return tok
    return None


def get_app(verb: str | None = None) -> Any:
    """The ``isac`` app (an :class:`IsacTyper`), built once, at the first call; with ``verb`` (one of
    :data:`CORE_VERBS`), the app with that verb alone, which imports only that verb's module: what
    ``isac up`` or ``isac ps`` runs (``isac --help`` and every other line get the whole app)."""
    if verb not in _APPS:
        _APPS[verb] = _build_app(verb)
    return _APPS[verb]


class _App:
    """:data:`app`: the app, built when it is first called or looked into. The ``isac`` script imports it
    (``from isac_arch.cli.main import app``), and so does each process spawned from that script, where it
    is never called."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        argv = kwargs.get("args")
        verb = _verb_of(list(sys.argv[1:] if argv is None else argv))
        return get_app(verb if verb in CORE_VERBS else None)(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:  # typer.main.get_command(app), CliRunner: the real app's
        return getattr(get_app(), name)


#: the ``isac`` app (see :class:`_App`)
app = _App()


def _build_app(only: str | None = None) -> Any:
    import importlib
    from typing import Annotated, Optional

    import typer

    from .common import clean_error, console, err_console

    def command(verb: str) -> Any:
        module, name, _, _ = CORE_VERBS[verb]
        return getattr(importlib.import_module(f".{module}", __package__), name)

    def register(verb: str) -> None:
        _, _, panel, short = CORE_VERBS[verb]
        app.command(verb, rich_help_panel=panel, short_help=short)(command(verb))

    class IsacTyper(typer.Typer):
        """The ``isac`` app: global options taken from anywhere on the line, and a mistake said in one line,
        never as a traceback (``ISAC_DEBUG=1`` shows it)."""

        def __call__(self, *args, **kwargs):  # noqa: ANN002, ANN003
            argv = kwargs.pop("args", None)
            argv = list(sys.argv[1:] if argv is None else argv)
            cmd = typer.main.get_command(self)  # built once: it costs a tenth of a second each time
            try:
                argv = take_global_options(argv, cmd)
            except ValueError as exc:
                err_console.print(f"error: {exc}", highlight=False, markup=False)
                sys.exit(2)
            try:
                return cmd(*args, args=argv, prog_name="isac", **kwargs)
            except KeyboardInterrupt:
                sys.exit(130)
            except Exception as exc:
                if os.environ.get("ISAC_DEBUG"):
                    raise
                err_console.print(f"error: {type(exc).__name__}: {clean_error(exc)} (ISAC_DEBUG=1 shows where)",
                                  highlight=False, markup=False)
                sys.exit(1)

    app = IsacTyper(
        name="isac",
        help="isac-arch: the ISAC cognitive architecture on a Zenoh blackboard, with a simulated arm.",
        no_args_is_help=True,
        add_completion=True,  # isac --install-completion / --show-completion [bash|zsh|fish]
        pretty_exceptions_enable=False,
    )

    def _version(value: bool) -> None:
        if value:
            from importlib.metadata import PackageNotFoundError, version

            try:
                v = version("isac-arch")
            except PackageNotFoundError:
                v = "unknown (not installed)"
            try:
                zv = version("eclipse-zenoh")
            except PackageNotFoundError:
                zv = "?"
            console.print(f"isac-arch {v} (eclipse-zenoh {zv}, python {sys.version.split()[0]})", highlight=False)
            raise typer.Exit()

    @app.callback()
    def _global(
        version: Annotated[bool, typer.Option("--version", is_eager=True, callback=_version,
                                              help="Print the version and exit")] = False,
        config: Annotated[Optional[Path], typer.Option("--config", "-c", help="Config file, for every verb (env "
                                                       "ISAC_CONFIG; default: the embedded default.toml)")] = None,
        port: Annotated[Optional[int], typer.Option(help="The group's router port, for every verb (beats "
                                                    "ISAC__ZENOH__LISTEN and the file)")] = None,
        robot: Annotated[Optional[str], typer.Option(help="The robot's name, for every verb (beats ISAC__ROBOT "
                                                     "and the file)")] = None,
        body: Annotated[Optional[str], typer.Option(help="The body (arm) the group drives, an isac_arch.bodies "
                                                    "entry point, for every verb (beats ISAC__BODY and the config "
                                                    "file)")] = None,
    ) -> None:
        """isac-arch: the ISAC cognitive architecture on a Zenoh blackboard, with a simulated arm.

        --config, --port, --robot and --body may stand anywhere on the line: the flag beats the environment
        (ISAC__...), which beats the file. Exit status: 0 done, 1 the group said no or is not there, 2 a bad
        argument (nothing was sent)."""

    def _register_skill_commands() -> None:
        """CLI verbs that skills ship (entry-point group ``isac_arch.commands``, a typer command function),
        e.g. the writing skill's ``isac demo``. A function may carry click's ``context_settings`` for its verb
        (``isac demo`` takes the flags of the demos other skills ship). A broken one is skipped with a log line."""
        from importlib.metadata import entry_points

        for ep in entry_points(group="isac_arch.commands"):
            try:
                obj = ep.load()
                if isinstance(obj, typer.Typer):  # a group of verbs a skill ships
                    panel = obj.info.rich_help_panel
                    help_ = _no_issue(obj.info.help if isinstance(obj.info.help, str) else None)
                    app.add_typer(obj, name=ep.name, rich_help_panel=panel if isinstance(panel, str) else SKILL_PANEL,
                                  help=help_, short_help=_short(help_))
                else:
                    app.command(ep.name, context_settings=getattr(obj, "context_settings", None),
                                rich_help_panel=getattr(obj, "rich_help_panel", SKILL_PANEL),
                                help=_no_issue(obj.__doc__), short_help=_short(_no_issue(obj.__doc__)))(obj)
            except Exception as exc:  # a broken skill must not take the CLI down
                logging.getLogger("isac.cli").error("command %s = %s cannot be loaded: %s", ep.name, ep.value, exc)

    if only is not None:  # one core verb: only its module is imported
        register(only)
        return app
    from .bench import bench_app, register_skill_benchmarks
    from .docs import docs_app
    from .memory import memory_app

    # `isac --help` shows its panels in the order of their first verb registered here; in a panel, the verbs,
    # then the groups of verbs, each in the order registered (a skill's where _register_skill_commands is called)
    register_skill_benchmarks()  # here, not on import: a skill's bench module imports isac_arch.cli.bench
    for verb in CORE_VERBS:
        register(verb)
        if verb == "listen":  # the skills' verbs (`isac demo`, ...) after the core's way to command
            _register_skill_commands()
    for name, group in (("memory", memory_app), ("docs", docs_app), ("bench", bench_app)):
        panel, short = GROUPS[name]
        app.add_typer(group, name=name, rich_help_panel=panel, short_help=short)

    return app


def _short(text: str | None) -> str | None:
    """A skill's verb in one line of ``isac --help``: its help's first sentence, or what comes before its
    first colon ("The surface the arm marks: save it ..." -> "The surface the arm marks.")."""
    if not text:
        return None
    first = text.strip().split("\n\n", 1)[0].replace("\n", " ")
    head = first.split(": ", 1)[0].split(". ", 1)[0].rstrip(".")
    return head + "."


def _no_issue(text: str | None) -> str | None:
    """Help without the issue numbers of the project's own tracker ("Words and phrases (issue 17): ..."): they
    mean nothing to a user."""
    import re

    return None if text is None else re.sub(r"\s*\(issues? [0-9][0-9, and]*\)", "", text)


def main() -> None:  # pragma: no cover - console script
    app()


if __name__ == "__main__":
    main()
