"""Benchmark: KITTI reader frames/s, odometry Hz, and the wrapper's cost over bare KISS-ICP.

Usage: python tools/bench_io_odometry.py KITTI_DRIVE_DIR [--runs 3] [--out bench.json]
(the drive needs its velodyne_points unpacked). Runs alternate wrapper and bare loops so
machine noise hits both alike; figures are medians over runs.
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from pathlib import Path

import numpy as np
from bench_output import emit  # tools/ is on sys.path when run as a script
from kiss_icp.kiss_icp import KissICP
from tqdm import tqdm

from online_trav.config import Config
from online_trav.odometry import NO_TIMES, Odometry, kiss_config
from online_trav.sources import open_source


def time_reader(spec: str) -> float:
    start = time.perf_counter()
    count = sum(1 for _ in open_source(spec))
    return count / (time.perf_counter() - start)


def time_wrapper(frames, config: Config) -> float:
    odometry = Odometry(config.odometry)
    start = time.perf_counter()
    for frame in frames:
        odometry.update(frame)
    return time.perf_counter() - start


def time_bare(scans: list[np.ndarray], config: Config) -> float:
    icp = KissICP(kiss_config(config.odometry))
    start = time.perf_counter()
    for xyz in scans:
        icp.register_frame(xyz, NO_TIMES)
    return time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("drive", type=Path)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--out", type=Path, default=Path("bench_results/io_odometry.json"))
    args = parser.parse_args()
    spec = f"kitti:{args.drive}"
    config = Config()
    frames = list(open_source(spec))
    scans = [np.ascontiguousarray(f.scan[:, :3], dtype=np.float64) for f in frames]
    reader, wrapper, bare = [], [], []
    for _ in tqdm(range(args.runs), desc="bench runs"):
        reader.append(time_reader(spec))
        wrapper.append(time_wrapper(frames, config))
        bare.append(time_bare(scans, config))
    ratios = [w / b for w, b in zip(wrapper, bare, strict=True)]
    result = {
        "machine": platform.processor() or platform.machine(),
        "frames": len(frames),
        "runs": args.runs,
        "reader_fps": round(statistics.median(reader), 2),
        "odometry_hz": round(len(frames) / statistics.median(wrapper), 2),
        "bare_kiss_icp_hz": round(len(frames) / statistics.median(bare), 2),
        "wrapper_over_bare": round(statistics.median(ratios), 4),
        "wrapper_over_bare_runs": [round(r, 4) for r in ratios],
        "goal_wrapper_over_bare": 1.05,
    }
    emit(result, args.out)


if __name__ == "__main__":
    main()
