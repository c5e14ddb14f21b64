"""Progress on stderr for long commands: a bar with elapsed time and ETA (rich).

Shown only on a terminal: when stderr is not a TTY (a script, a pipe, CI) or
progress is switched off (``formation-mpc --no-progress``), nothing is drawn,
so scripted output stays exactly what the command prints. Never on stdout.
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from typing import Any

_enabled: list[bool] = [True]  # the CLI's --no-progress, read per call


def set_enabled(on: bool) -> None:
    """Switch progress bars on or off for this process (the CLI's ``--no-progress``)."""
    _enabled[0] = bool(on)


def shown(console: Any | None = None) -> bool:
    """Whether a bar would be drawn: progress on, and stderr (or ``console``) a terminal."""
    if not _enabled[0]:
        return False
    if console is not None:
        return bool(console.is_terminal)
    return sys.stderr.isatty()


@contextmanager
def progress_bar(
    description: str, total: float, console: Any | None = None, unit: str = ""
) -> Iterator[Callable[..., None]]:
    """A bar from 0 to ``total``; yields ``advance(to=None, by=1.0, note="", total=None)``.

    ``advance(to=x)`` sets the completed amount, ``advance(by=d)`` adds to it;
    ``note`` replaces the text after the bar; ``total`` changes the amount of
    work. With no terminal (see
    :func:`shown`) the yielded function does nothing.

    Parameters
    ----------
    description : str
        Text before the bar.
    total : float
        Amount of work (runs, frames, simulated seconds, ...).
    console : rich.console.Console, optional
        Where to draw (default: a console on stderr).
    unit : str
        Shown after the completed/total figures (e.g. ``"s"``).
    """
    if not shown(console):
        yield lambda to=None, by=1.0, note="", total=None: None
        return
    from rich.console import Console
    from rich.progress import (
        BarColumn,
        MofNCompleteColumn,
        Progress,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )

    counts = MofNCompleteColumn() if not unit else TextColumn(
        f"{{task.completed:.1f}}/{{task.total:.1f}} {unit}"
    )
    bar = Progress(
        TextColumn("{task.description}"), BarColumn(), counts,
        TextColumn("elapsed"), TimeElapsedColumn(), TextColumn("eta"), TimeRemainingColumn(),
        TextColumn("{task.fields[note]}"),
        console=console or Console(stderr=True), transient=False,
    )
    with bar:
        task = bar.add_task(description, total=total, note="")

        def advance(
            to: float | None = None, by: float = 1.0, note: str = "", total: float | None = None
        ) -> None:
            if total is not None:
                bar.update(task, total=total)
            if to is not None:
                bar.update(task, completed=to, note=note)
            else:
                bar.update(task, advance=by, note=note)

        yield advance
