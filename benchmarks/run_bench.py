"""Run ``formation-mpc bench`` in-process and keep its table and JSON under benchmarks/results/.

Usage::

    python benchmarks/run_bench.py            # the full benchmark (a few minutes)
    python benchmarks/run_bench.py --quick    # the short version

The measurements are :func:`formation_mpc.experiments.bench.run_bench`; see that module for
what each figure means. Start-up and from-outside timings are
``benchmarks/startup.py``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from formation_mpc.experiments.bench import format_report, run_bench


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark, print the tables, write ``bench.json`` and ``bench.txt``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="the short version")
    parser.add_argument(
        "--out", type=Path, default=Path(__file__).parent / "results", help="folder for bench.json/.txt"
    )
    args = parser.parse_args(argv)
    report = run_bench(quick=args.quick, progress=lambda m: print(f"bench: {m}", file=sys.stderr))
    table = format_report(report)
    print(table)
    args.out.mkdir(parents=True, exist_ok=True)
    stem = "bench_quick" if args.quick else "bench"
    (args.out / f"{stem}.json").write_text(json.dumps(report.to_dict(), indent=2) + "\n", encoding="utf-8")
    (args.out / f"{stem}.txt").write_text(table + "\n", encoding="utf-8")
    print(f"wrote {args.out / (stem + '.json')} and {stem}.txt", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
