"""Time the CLI from outside the process: start-up, a whole run, and the real-time factor they imply.

Usage::

    python benchmarks/startup.py [--repeats 7] [--strategy dual] [--path curved]

Each round runs, interleaved so that all see the same machine load:

* ``formation-mpc --help`` (the CLI's start-up: interpreter, typer, the command table);
* ``formation-mpc run --strategy S --path P --duration DT`` (one control step: the
  start-up of a run, i.e. imports of numpy/scipy/daqp/numba, loading the cached
  kernels, building the scenario, one step, metrics);
* ``formation-mpc run --strategy S --path P`` (the whole run).

Medians over the rounds are reported with two real-time factors from outside:
``sim_time / (run - help)`` and ``(sim_time - dt) / (run - one_step)`` (the
second takes the run's own fixed start-up away too). One more run with an
empty numba cache (``NUMBA_CACHE_DIR`` set to a fresh folder) shows what the
very first run after installing costs, when the kernels are compiled.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def _cli() -> list[str]:
    exe = shutil.which("formation-mpc")
    return [exe] if exe else [sys.executable, "-m", "formation_mpc.cli"]


def _wall(cmd: list[str], env: dict[str, str] | None = None) -> float:
    start = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=env)
    return time.perf_counter() - start


def measure(strategy: str, path: str, repeats: int) -> dict:
    """Median wall times (s) of ``--help``, a one-step run and a whole run, and what they imply."""
    cli = _cli()
    base = [*cli, "run", "--strategy", strategy, "--path", path]
    with tempfile.TemporaryDirectory() as tmp:
        _wall([*base, "--out", tmp])  # warm the numba cache and the OS file cache; read the metrics
        metrics = json.loads((Path(tmp) / "metrics.json").read_text(encoding="utf-8"))
        with tempfile.TemporaryDirectory() as cache:
            cold = _wall([*base], env={**os.environ, "NUMBA_CACHE_DIR": cache})
    dt = metrics["sim_time_s"] / metrics["steps"]
    times: dict[str, list[float]] = {"help": [], "one_step": [], "run": []}
    for _ in range(repeats):
        times["help"].append(_wall([*cli, "--help"]))
        times["one_step"].append(_wall([*base, "--duration", f"{dt:g}"]))
        times["run"].append(_wall(base))
    med = {k: float(np.median(v)) for k, v in times.items()}
    sim = float(metrics["sim_time_s"])
    return {
        "command": " ".join(["formation-mpc", *base[len(cli):]]),
        "repeats": repeats,
        "sim_time_s": sim,
        "steps": metrics["steps"],
        "in_process_realtime_factor": metrics["realtime_factor"],
        "help_s": med["help"],
        "one_step_run_s": med["one_step"],
        "run_s": med["run"],
        "first_run_cold_numba_cache_s": cold,
        "realtime_factor_minus_help": sim / (med["run"] - med["help"]),
        "realtime_factor_minus_one_step_run": (sim - dt) / (med["run"] - med["one_step"]),
        "samples_s": times,
    }


def main(argv: list[str] | None = None) -> int:
    """Measure, print a summary, write ``benchmarks/results/startup.json``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--strategy", default="dual")
    parser.add_argument("--path", default="curved")
    parser.add_argument("--out", type=Path, default=Path(__file__).parent / "results" / "startup.json")
    args = parser.parse_args(argv)
    result = measure(args.strategy, args.path, args.repeats)
    print(f"{result['command']}  ({result['steps']} steps, {result['sim_time_s']:.2f} s simulated)")
    print(f"  formation-mpc --help           {result['help_s'] * 1e3:8.0f} ms  (median of {args.repeats})")
    print(f"  one-step run (start-up of run) {result['one_step_run_s'] * 1e3:8.0f} ms")
    print(f"  whole run                      {result['run_s'] * 1e3:8.0f} ms")
    print(f"  first run, empty numba cache   {result['first_run_cold_numba_cache_s'] * 1e3:8.0f} ms")
    print(f"  real-time factor, run - help:          {result['realtime_factor_minus_help']:7.1f}x")
    print(f"  real-time factor, run - one-step run:  {result['realtime_factor_minus_one_step_run']:7.1f}x")
    print(f"  real-time factor inside the process:   {result['in_process_realtime_factor']:7.1f}x")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return 0


if __name__ == "__main__":
    sys.exit(main())
