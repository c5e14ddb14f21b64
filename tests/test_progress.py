"""Progress bars: elapsed time and ETA on a terminal, nothing when not a terminal or switched off."""

from __future__ import annotations

import io

import pytest

from formation_mpc.outputs import progress


@pytest.fixture
def terminal():
    from rich.console import Console

    stream = io.StringIO()
    yield Console(file=stream, force_terminal=True, width=120), stream
    progress.set_enabled(True)


def test_bar_on_a_terminal_shows_elapsed_and_eta(terminal):
    console, stream = terminal
    with progress.progress_bar("frames", 4, console=console) as advance:
        for _ in range(4):
            advance(note="frame")
    text = stream.getvalue()
    assert "frames" in text and "4/4" in text and "elapsed" in text and "eta" in text
    assert "0:00:0" in text  # rich's elapsed time column


def test_bar_with_a_unit_and_a_new_total(terminal):
    console, stream = terminal
    with progress.progress_bar("simulating", 1.0, console=console, unit="s") as advance:
        advance(to=2.5, total=10.0)
    assert "2.5/10.0 s" in stream.getvalue()


def test_no_bar_when_switched_off_or_not_a_terminal(terminal):
    console, stream = terminal
    progress.set_enabled(False)
    with progress.progress_bar("frames", 3, console=console) as advance:
        advance()
    assert stream.getvalue() == ""
    progress.set_enabled(True)
    from rich.console import Console

    piped = io.StringIO()
    with progress.progress_bar("frames", 3, console=Console(file=piped, force_terminal=False)) as advance:
        advance()
    assert piped.getvalue() == ""


def test_scripted_run_output_stays_clean(cli, tmp_path):
    code, out, err = cli("run", "--duration", "0.3", "--out", str(tmp_path / "r"))
    assert code == 0, err
    assert out.count("\n") == 1 and "elapsed" not in err and "eta" not in err
    code, out, _ = cli("--no-progress", "run", "--duration", "0.3", "--json")
    assert code == 0 and out.startswith("{")
