"""The traversability grid's update per frame (``mapping``), as JSON: p50 and p95 in ms.

    python tools/bench_grid.py [--source synthetic:unpaved] [--frames 60] [--runs 5]
        [--config FILE] [--set dotted.key=value ...] [--out FILE]

``--frames`` frames of the source are read first (not timed), with their poses (the
source's ground-truth poses, as odometry would give, or KISS-ICP's where it has none), and
a score map per frame (the frame's ground truth with its 255 band at 0.5: every projected
point has a score, as a model's map gives one everywhere; 0.5 everywhere where the source
has no ground truth). Each run feeds them, in order, to a fresh
``TraversabilityMap`` at the configured size and times each update (the grid following the
pose, the projection, the fusion; not the ground-truth figures, which are an evaluation's).
Reports the median over the runs of each run's p50 and p95. Threads of numpy's BLAS are
pinned to 1 (the update runs on one core, on the session's bookkeeping thread).
"""

from __future__ import annotations

import os

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
from bench_output import emit  # noqa: E402  (tools/ is on sys.path when run as a script)

from online_trav.config import load_config  # noqa: E402
from online_trav.frames import IGNORE  # noqa: E402
from online_trav.mapping import TraversabilityMap  # noqa: E402
from online_trav.odometry import Odometry  # noqa: E402
from online_trav.sources import open_source  # noqa: E402


def _score_map(frame) -> np.ndarray:
    """The frame's ground truth with its 255 band at 0.5, or 0.5 everywhere for a source
    without one (a KITTI drive): every projected point has a score either way."""
    if frame.gt_mask is None:
        return np.full(frame.image.shape[:2], 0.5, np.float32)
    score = frame.gt_mask.astype(np.float32)
    score[frame.gt_mask == IGNORE] = 0.5
    return score


def _poses(frames: list, config) -> list:
    """The source's ground-truth poses, or KISS-ICP's where it has none (a KITTI drive)."""
    if all(frame.gt_pose is not None for frame in frames):
        return [frame.gt_pose for frame in frames]
    odometry = Odometry(config.odometry)
    return [odometry.update(frame) for frame in frames]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--source", default="synthetic:unpaved")
    parser.add_argument("--frames", type=int, default=60, help="frames per run")
    parser.add_argument("--runs", type=int, default=5, help="runs (median reported, >= 3)")
    parser.add_argument("--config", default=None)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--out", type=Path, default=None, help="also write the JSON here")
    args = parser.parse_args()
    if args.runs < 3:
        parser.error(f"--runs {args.runs}: the median needs at least 3 runs")
    config = load_config(args.config, args.overrides)
    frames = list(open_source(args.source, config, stop=args.frames))
    scores = [_score_map(frame) for frame in frames]
    poses = _poses(frames, config)
    p50, p95, points = [], [], []
    for _ in range(args.runs):
        grid_map = TraversabilityMap(config.mapping, config.vehicle.ground_z)
        for frame, score, pose in zip(frames, scores, poses, strict=True):
            grid_map.update(frame, score, pose)
        ms = np.asarray(grid_map.update_ms)
        p50.append(float(np.percentile(ms, 50)))
        p95.append(float(np.percentile(ms, 95)))
        points.append(grid_map.points / len(frames))
    m = config.mapping
    emit(
        {
            "source": args.source,
            "frames_per_run": len(frames),
            "runs": args.runs,
            "cell_m": m.cell_m,
            "extent_m": m.extent_m,
            "cells": m.cells,
            "scan_points": int(np.median([len(f.scan) for f in frames])),
            "fused_points_per_frame": round(statistics.median(points)),
            "update_ms_p50": round(statistics.median(p50), 3),
            "update_ms_p95": round(statistics.median(p95), 3),
            "update_ms_p50_runs": [round(v, 3) for v in p50],
            "update_ms_p95_runs": [round(v, 3) for v in p95],
            "goal_ms_p95": 10.0,
            "machine": f"{platform.machine()}, {os.cpu_count()} cores",
        },
        args.out,
    )


if __name__ == "__main__":
    main()
