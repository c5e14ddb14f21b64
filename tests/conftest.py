"""Shared test helpers."""

from __future__ import annotations

import sys
from collections.abc import Callable

import pytest

from formation_mpc.cli import main


@pytest.fixture
def cli(monkeypatch, capsys) -> Callable[..., tuple[int, str, str]]:
    """Run ``formation-mpc ARGS`` in this process: ``cli(*args) -> (exit status, stdout, stderr)``."""

    def run(*args: str) -> tuple[int, str, str]:
        monkeypatch.setattr(sys, "argv", ["formation-mpc", *args])
        code = 0
        try:
            main()
        except SystemExit as exc:
            code = int(exc.code or 0)
        captured = capsys.readouterr()
        return code, captured.out, captured.err

    return run
