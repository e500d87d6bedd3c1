"""Progress bars on stderr for the commands that can take more than a few seconds.

Library functions take an optional ``progress(stage, done=None, total=None)`` callback and never
draw anything themselves; the CLI passes the one :func:`bars` yields. A bar appears only when
stderr is a terminal and ``bimloc --quiet`` was not given, so scripts, pipes and CI logs stay
clean; a counted bar waits ``delay`` seconds so quick runs do not flash one. A stage without
counts shows a pulsing bar at once, finished when the next stage begins.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

Progress = Callable[..., None]  # progress(stage: str, done: int | None = None, total: int | None = None)

_QUIET = [False]


def set_quiet(quiet: bool) -> None:
    """``bimloc --quiet``: no progress bars in this process."""
    _QUIET[0] = quiet


def shown() -> bool:
    return not _QUIET[0] and sys.stderr.isatty()


@contextmanager
def bars(delay: float = 1.0) -> Iterator[Progress]:
    """A ``progress(stage, done=None, total=None)`` callback drawing one rich bar per stage on
    stderr (transient: gone when the command prints its result)."""
    start = time.perf_counter()
    live: list = []
    tasks: dict[str, object] = {}
    totals: dict[str, int | None] = {}
    last: list[str] = []
    enabled = shown()

    def update(stage: str, done: int | None = None, total: int | None = None) -> None:
        if not enabled:
            return
        if not live:
            if done is not None and time.perf_counter() - start < delay:
                return  # counted work: a bar only once it has run a while (a stage shows at once)
            from rich.console import Console
            from rich.progress import Progress as Rich

            live.append(Rich(console=Console(stderr=True), transient=True))
            live[0].start()
        bar = live[0]
        if last and last[0] != stage and totals[last[0]] is None:
            bar.update(tasks[last[0]], total=1, completed=1)  # a stage without counts ends here
        if stage not in tasks:
            tasks[stage] = bar.add_task(stage, total=total)
        totals[stage] = total
        bar.update(tasks[stage], completed=done or 0, total=total)
        last[:] = [stage]

    try:
        yield update
    finally:
        if live:
            live[0].stop()
