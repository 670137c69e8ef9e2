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
    "benchmarks.bench_live",
    "benchmarks.bench_voxels",
    "benchmarks.bench_stripes",
    "benchmarks.bench_fabscan",
    "benchmarks.bench_triangulation",
    "benchmarks.bench_frames_in",
    "benchmarks.bench_lasers_together",
    "benchmarks.bench_calibration",
    "benchmarks.bench_gng",
    "benchmarks.bench_model",
    "benchmarks.bench_sensitivity",
    "benchmarks.bench_replay",
    "benchmarks.bench_scale",
    "benchmarks.bench_batch",
)

# The table printed at the end: (what, figure name); a figure's baseline or peer, where it has
# one, is printed beside it.
SUMMARY = (
    (
        "stripe extraction, gaussian, 640×480, one core (frames/s; baseline Horus-style CoM)",
        "stripes_gaussian_640x480",
    ),
    ("stripe RMS error, gaussian, SNR 40 (px)", "stripes_synthetic_snr40_gaussian_rms"),
    (
        "real FabScanPi scan, laser 0 to 1, median (mm; baseline the reference pipeline)",
        "fabscan_scan_gaussian_median_0_to_1",
    ),
    (
        "real FabScanPi scan, laser 0 points kept (baseline the reference pipeline)",
        "fabscan_scan_gaussian_points_0",
    ),
    ("triangulation (points/s)", "triangulation_points_per_s"),
    (
        "PNG files to voxels (frames/s; baseline each sweep read when reached)",
        "frames_in_png",
    ),
    ("Netpbm files to voxels (frames/s; baseline as above)", "frames_in_netpbm"),
    ("recording as Netpbm (frames/s; baseline PNG)", "record_netpbm_frames_per_s"),
    ("voxel IoU on Fig. 10", "triangulation_voxel_iou"),
    (
        "lasers together, points/s captured at 30 fps (baseline one laser after another)",
        "together_capture_points_per_s",
    ),
    ("lasers together, 3D error median (mm; baseline one by one)", "together_error_median"),
    ("GNG at 250 nodes (signals/s)", "gng_signals_per_s_250_nodes"),
    ("MDP GrowingNeuralGasNode at 250 nodes (signals/s)", "gng_mdp_signals_per_s_250_nodes"),
    ("GNG grid at 20,000 nodes (signals/s)", "gng_grid_signals_per_s_20000_nodes"),
    (
        "Table 1, 250 nodes, paper's measure (mm; baseline the paper)",
        "model_fig10_250_paper_measure",
    ),
    ("Table 1, 250 nodes, point to mesh (mm; baseline the paper)", "model_fig10_250_point_to_mesh"),
    ("replay of Fig. 10, the whole process, warm (s)", "replay_fig10_total"),
    ("  over its computing stages (x)", "replay_fig10_total_over_computing"),
    ("  cold, every kernel compiled (s; baseline warm)", "replay_fig10_cold_total"),
    (
        "live model update per sweep (ms; baseline a fit from scratch)",
        "live_model_update_per_sweep",
    ),
    (
        "live model after the last sweep, 250 nodes (mm; baseline the replay's 8 seeds)",
        "live_model_fig10_250_paper_measure",
    ),
    ("  triangulation (s)", "replay_fig10_triangulation"),
    ("  CAD subtraction (s)", "replay_fig10_cad"),
    ("  density (s)", "replay_fig10_density"),
    ("  GNG, 250 nodes (s)", "replay_fig10_gng"),
    ("  output files (s)", "replay_fig10_output"),
    ("  pictures, beyond those drawn beside the computing (s)", "replay_fig10_pictures"),
    ("replay peak memory (MiB)", "replay_fig10_peak_memory"),
    ("4 x 4 x 2 m cell, obstacle voxels", "scale_cell_obstacle_voxels"),
    ("  replay at 5,000, 10,000 and 20,000 nodes (s)", "scale_cell_replay_total"),
    ("  peak memory (MiB)", "scale_cell_replay_peak_memory"),
    ("  model cost ~ nodes^k, k", "scale_model_exponent_in_nodes"),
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
    print(_summary(results))
    out = Path(__file__).with_name("results.json")
    out.write_text(json.dumps(results, indent=2) + "\n")
    print(f"wrote {out}", file=sys.stderr)
    return 0


def _summary(results: dict[str, dict]) -> str:
    """The SUMMARY figures as a text table, those measured in this run."""
    rows = [("", "value", "baseline", "ratio")]
    for label, name in SUMMARY:
        if name in results:
            r = results[name]
            baseline = "" if r["baseline"] is None else f"{r['baseline']:.4g}"
            ratio = "" if r["ratio"] is None else f"{r['ratio']:.2f}x"
            rows.append((label, f"{r['value']:.4g} {r['unit']}", baseline, ratio))
    widths = [max(len(row[k]) for row in rows) for k in range(4)]
    lines = ["  ".join(cell.ljust(w) for cell, w in zip(row, widths, strict=True)) for row in rows]
    return "\n".join(["", "summary", *lines])


if __name__ == "__main__":
    sys.exit(main())
