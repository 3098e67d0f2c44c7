"""The benchmarks' shared parts: a progress bar (:func:`progress_bar`), and the learning pipeline's bench
(:mod:`isac_handwriting.bench.learning`, ``isac bench learning``)."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager

__all__ = ["progress_bar"]


@contextmanager
def progress_bar(description: str, total: int, enabled: bool = True) -> Iterator[Callable[[], None]]:
    """A transient progress bar on stderr while the block runs; yields ``advance()`` (a no-op if not enabled)."""
    if not enabled:
        yield lambda: None
        return
    import sys

    if not sys.stderr.isatty():  # a log file: a plain line every 5 % (a live bar would print nothing until the end)
        done = [0]
        every = max(1, total // 20)

        def advance() -> None:
            done[0] += 1
            if done[0] % every == 0 or done[0] == total:
                print(f"{description}: {done[0]}/{total}", file=sys.stderr, flush=True)

        yield advance
        return
    from rich.console import Console
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

    with Progress(TextColumn("{task.description}"), BarColumn(), MofNCompleteColumn(), TimeRemainingColumn(),
                  console=Console(stderr=True), transient=True) as prog:
        task = prog.add_task(description, total=total)
        yield lambda: prog.advance(task)
