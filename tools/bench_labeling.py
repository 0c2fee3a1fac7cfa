"""Labeling benchmark: time per frame and the trajectory buffer's memory.

    python tools/bench_labeling.py --kitti DRIVE_DIR --out bench_labeling.json

Time: every scan of the KITTI drive is labelled at the configured horizon (100): its future
is the drive's own odometry poses, held at the last one where the 78-frame drive runs out,
so every frame draws a full horizon of contacts. Odometry runs first and is not timed;
medians per stage (denoising, occlusion, selection of the returns near the contacts,
projection) and in total, after one warm-up frame (open3d's first call), over all frames
and over those with contact points in the image (the others skip denoising and occlusion).

KITTI check: the share of LiDAR-hit positive pixels more than 0.3 m above the ground.

Memory: a long synthetic stream (``--synthetic-frames`` rendered frames replayed with fresh
copies of their arrays and their trajectory continued, ``--stream-frames`` in all) goes
through a ``Labeler``; Python-traced memory is sampled as it runs and must stay flat.
"""

from __future__ import annotations

import argparse
import statistics
import time
import tracemalloc
from dataclasses import replace
from pathlib import Path

import numpy as np
from bench_output import emit  # tools/ is on sys.path when run as a script

from online_trav.config import Config, load_config
from online_trav.frames import Frame
from online_trav.labeling import Labeler, label_frame
from online_trav.labeling.metrics import above_ground_share
from online_trav.odometry import Odometry
from online_trav.sources import open_source

STAGES = ("denoise", "occlusion", "select", "projection")


def kitti_drive(drive: str, cfg: Config) -> tuple[list[Frame], list[np.ndarray]]:
    """The drive's frames and their odometry poses (computed before any timing)."""
    frames, poses = [], []
    odometry = Odometry(cfg.odometry)
    for frame in open_source(f"kitti:{drive}", cfg):
        frames.append(frame)
        poses.append(odometry.update(frame))
    return frames, poses


def kitti_above_ground(frames: list[Frame], poses: list[np.ndarray], cfg: Config) -> dict:
    """Streamed labels of the drive (flushed with the future it has): the share of LiDAR-hit
    positive pixels more than 0.3 m above the ground (the car ahead), ground by RANSAC."""
    labeler = Labeler(cfg)
    labels = [lf for f, p in zip(frames, poses, strict=True) for lf in labeler.push(f, p)]
    labels += labeler.flush()
    return above_ground_share(labels, cfg.vehicle.ground_z)


def bench_time(frames: list[Frame], poses: list[np.ndarray], cfg: Config) -> dict:
    horizon = cfg.labeling.horizon
    totals, in_view, stages = [], [], {s: [] for s in STAGES}
    for i, frame in enumerate(frames):
        future = poses[i + 1 : i + 1 + horizon]
        future += [poses[-1]] * (horizon - len(future))
        start = time.perf_counter()
        labeled = label_frame(frame, poses[i], np.array(future), cfg)
        elapsed = (time.perf_counter() - start) * 1000.0
        if i == 0:
            continue  # warm-up: open3d's first neighbour search
        totals.append(elapsed)
        if labeled.info["contacts_in_view"]:
            in_view.append(elapsed)
            for s in STAGES:
                stages[s].append(labeled.info["timing_ms"][s])
    return {
        "frames": len(totals),
        "horizon": horizon,
        "median_ms": statistics.median(totals),
        "p90_ms": float(np.percentile(totals, 90)),
        "frames_with_contacts_in_view": len(in_view),
        "median_ms_contacts_in_view": statistics.median(in_view),
        "median_stage_ms_contacts_in_view": {s: statistics.median(v) for s, v in stages.items()},
    }


def bench_memory(cfg: Config, rendered: int, total: int, every: int) -> dict:
    source = open_source("synthetic:unpaved", cfg, stop=rendered)
    frames = list(source)
    step = frames[-1].gt_pose @ np.linalg.inv(frames[0].gt_pose)  # one replay's motion
    labeler = Labeler(cfg)
    tracemalloc.start()
    samples, emitted, lap = [], 0, np.eye(4)
    for i in range(total):
        k, j = divmod(i, len(frames))
        if j == 0 and k:
            lap = lap @ step
        base = frames[j]
        frame = replace(
            base,
            index=i,
            time=i / source.rate_hz,
            image=base.image.copy(),
            scan=base.scan.copy(),
            gt_mask=base.gt_mask.copy(),
        )
        emitted += len(labeler.push(frame, lap @ base.gt_pose))
        if (i + 1) % every == 0:
            samples.append(
                {
                    "frames": i + 1,
                    "buffered": len(labeler.buffer),
                    "traced_mib": tracemalloc.get_traced_memory()[0] / 2**20,
                }
            )
    tracemalloc.stop()
    later = [s["traced_mib"] for s in samples if s["frames"] > 2 * cfg.labeling.horizon]
    return {
        "stream_frames": total,
        "emitted": emitted,
        "samples": samples,
        "growth_mib_after_2_horizons": max(later) - min(later) if later else None,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--kitti", required=True, help="KITTI raw drive folder")
    parser.add_argument("--kitti-config", default="configs/kitti.yaml")
    parser.add_argument("--synthetic-frames", type=int, default=120)
    parser.add_argument("--stream-frames", type=int, default=1500)
    parser.add_argument("--every", type=int, default=100)
    parser.add_argument("--skip-memory", action="store_true")
    parser.add_argument("--out", type=Path, default=None)
    args = parser.parse_args()
    kitti_cfg = load_config(args.kitti_config)
    frames, poses = kitti_drive(args.kitti, kitti_cfg)
    result = {
        "time": bench_time(frames, poses, kitti_cfg),
        "kitti_above_ground": kitti_above_ground(frames, poses, kitti_cfg),
    }
    if not args.skip_memory:
        result["memory"] = bench_memory(
            Config(), args.synthetic_frames, args.stream_frames, args.every
        )
    emit(result, args.out)


if __name__ == "__main__":
    main()
