"""Run every benchmark and write their figures to benchmarks/results.json.

Each benchmark module has ``run() -> list[Figure]``; a figure prints as
``name: value unit`` and, where a baseline was measured in the same run,
``(baseline: value unit, ratio Nx)``.
"""

from __future__ import annotations

import datetime
import importlib
import json
import platform
import sys
from pathlib import Path

from benchmarks.figures import Figure

MODULES = (
    "benchmarks.bench_simulator",
    "benchmarks.bench_drivers",
    "benchmarks.bench_voxels",
    "benchmarks.bench_stripes",
    "benchmarks.bench_triangulation",
    "benchmarks.bench_calibration",
    "benchmarks.bench_gng",
)


def main() -> int:
    results: dict[str, dict] = {}
    machine = f"{platform.node()} {platform.machine()} {platform.processor() or ''}".strip()
    date = datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds")
    for name in MODULES:
        figures: list[Figure] = importlib.import_module(name).run()
        for figure in figures:
            print(figure.line(), flush=True)
            results[figure.name] = {**figure.as_dict(), "machine": machine, "date": date}
    out = Path(__file__).with_name("results.json")
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
