"""Shared test helpers, and the hypothesis settings profiles the property tests run under."""

from __future__ import annotations

import os
import sys
from collections.abc import Callable

import pytest
from hypothesis import HealthCheck, settings

from formation_mpc.cli import main

# Property tests draw their examples from a fixed seed by default, so that every run of
# ``python -m pytest`` (CI's included) checks the same inputs and a red run can be
# repeated. ``HYPOTHESIS_PROFILE=dev`` draws new examples on every run (and keeps the
# failing ones in .hypothesis/) to look for inputs the fixed draw misses; a failure it
# finds is kept as an explicit @example or a test of its own (docs/testing.md).
# A test's own @settings overrides the profile's values it names.
settings.register_profile(
    "ci",
    derandomize=True,
    database=None,
    deadline=None,
    print_blob=True,
    # a slow machine must not turn a run red: the too-slow check depends on the machine
    suppress_health_check=[HealthCheck.too_slow],
)
settings.register_profile("dev", derandomize=False, deadline=None, print_blob=True)
PROFILE = os.environ.get("HYPOTHESIS_PROFILE", "ci") or "ci"
if PROFILE not in ("ci", "dev"):
    raise pytest.UsageError(f"HYPOTHESIS_PROFILE={PROFILE!r}: use 'ci' (the default, derandomized) or 'dev'")
settings.load_profile(PROFILE)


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
