"""Frames per second of the synthetic source (camera and LiDAR together), as JSON.

    python tools/bench_synthetic.py [--source synthetic:unpaved] [--frames 30] [--runs 3]
        [--config FILE] [--set dotted.key=value ...]

Each run renders ``--frames`` consecutive frames after the previous run's; the first frame
(which builds the tile window) is rendered before timing. Reports the median of the runs,
and camera-only and LiDAR-only medians for the breakdown.
"""

from __future__ import annotations

import argparse
import json
import platform
import statistics
import time

from online_trav.config import load_config
from online_trav.sources import open_source


def _run(source, start: int, frames: int, camera: bool, lidar: bool) -> float:
    t0 = time.perf_counter()
    for i in range(start, start + frames):
        source.simulate(i, camera=camera, lidar=lidar)
    return frames / (time.perf_counter() - t0)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--source", default="synthetic:unpaved")
    parser.add_argument("--frames", type=int, default=30, help="frames per run")
    parser.add_argument("--runs", type=int, default=3, help="runs (median reported, >= 3)")
    parser.add_argument("--config", default=None)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args = parser.parse_args()
    if args.runs < 3:
        parser.error(f"--runs {args.runs}: the median needs at least 3 runs")
    config = load_config(args.config, args.overrides)
    t0 = time.perf_counter()
    source = open_source(args.source, config)
    source.simulate(0)
    startup = time.perf_counter() - t0
    needed = 1 + 3 * args.runs * args.frames
    if source.raw_length() < needed:
        parser.error(f"--source {args.source} has {source.raw_length()} frames, needs {needed}")
    results = {}
    start = 1
    for name, camera, lidar in (
        ("both", True, True),
        ("camera", True, False),
        ("lidar", False, True),
    ):
        fps = []
        for _ in range(args.runs):
            fps.append(_run(source, start, args.frames, camera, lidar))
            start += args.frames
        results[name] = fps
    cam = config.synthetic.camera
    lid = config.synthetic.lidar
    print(
        json.dumps(
            {
                "source": args.source,
                "image_size": [cam.width, cam.height],
                "lidar": {"beams": lid.beams, "azimuth_steps": lid.azimuth_steps},
                "frames_per_run": args.frames,
                "runs": args.runs,
                "fps_median": round(statistics.median(results["both"]), 2),
                "fps_runs": [round(f, 2) for f in results["both"]],
                "camera_only_fps_median": round(statistics.median(results["camera"]), 2),
                "lidar_only_fps_median": round(statistics.median(results["lidar"]), 2),
                "startup_s": round(startup, 2),
                "machine": f"{platform.machine()}, {platform.processor() or 'cpu'}",
            },
            indent=2,
        )
    )


if __name__ == "__main__":
    main()
