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


_APP: Any = None


def get_app() -> Any:
    """The ``isac`` app (an :class:`IsacTyper`), built once, at the first call."""
    global _APP
    if _APP is None:
        _APP = _build_app()
    return _APP


class _App:
    """:data:`app`: the app, built when it is first called or looked into. The ``isac`` script imports it
    (``from isac_arch.cli.main import app``), and so does each process spawned from that script, where it
    is never called."""

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return get_app()(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:  # typer.main.get_command(app), CliRunner: the real app's
        return getattr(get_app(), name)


#: the ``isac`` app (see :class:`_App`)
app = _App()


def _build_app() -> Any:
    from typing import Annotated, Optional

    import typer

    from .arm import observe_cmd, render_cmd, reset_cmd, teach_cmd
    from .bag import record_cmd, replay_cmd
    from .bench import bench_app, register_skill_benchmarks
    from .bodies import bodies_cmd
    from .bus import inject_cmd, say_cmd, watch_cmd
    from .common import clean_error, console, err_console
    from .docs import docs_app
    from .group import down_cmd, ps_cmd, restart_cmd, up_cmd
    from .memory import memory_app, skills_cmd
    from .speech import listen_cmd
    from .tools import call_cmd, graph_cmd, logs_cmd, topics_cmd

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
                    app.add_typer(obj, name=ep.name)
                else:
                    app.command(ep.name, context_settings=getattr(obj, "context_settings", None))(obj)
            except Exception as exc:  # a broken skill must not take the CLI down
                logging.getLogger("isac.cli").error("command %s = %s cannot be loaded: %s", ep.name, ep.value, exc)

    # `isac --help` lists the verbs, then the groups of verbs, each in the order registered here (a skill's verbs
    # and groups where _register_skill_commands is called)
    app.add_typer(docs_app, name="docs")
    register_skill_benchmarks()  # here, not on import: a skill's bench module imports isac_arch.cli.bench
    app.add_typer(bench_app, name="bench")
    app.add_typer(memory_app, name="memory")

    app.command("teach")(teach_cmd)
    app.command("render")(render_cmd)
    app.command("reset")(reset_cmd)
    app.command("observe")(observe_cmd)
    app.command("logs")(logs_cmd)
    app.command("topics")(topics_cmd)
    app.command("call")(call_cmd)
    app.command("graph")(graph_cmd)
    app.command("record")(record_cmd)
    app.command("replay")(replay_cmd)
    app.command("listen")(listen_cmd)
    _register_skill_commands()
    app.command("skills")(skills_cmd)
    app.command("bodies")(bodies_cmd)
    app.command("up")(up_cmd)
    app.command("down")(down_cmd)
    app.command("ps")(ps_cmd)
    app.command("restart")(restart_cmd)
    app.command("watch")(watch_cmd)
    app.command("inject")(inject_cmd)
    app.command("say")(say_cmd)

    return app


def main() -> None:  # pragma: no cover - console script
    get_app()()


if __name__ == "__main__":
    main()
