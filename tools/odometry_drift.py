"""KISS-ICP against a source's ground-truth poses: does the odometry still track?

    python tools/odometry_drift.py "synthetic:unpaved?seed=0&hazards=1" --stop 300 [--set K=V]

Runs the odometry the labeler uses over the frames (LiDAR only, no camera where the source
can skip it) and prints JSON: the path driven, the worst and last position errors, their
share of the path, and the RMSE of the position error over all frames (the trajectory
error: both trajectories start at the first frame's LiDAR frame, so no alignment), as
``odometry.Drift`` gives them to the label summary too.
"""

from __future__ import annotations

import argparse
import json

from tqdm import tqdm

from online_trav.config import load_config
from online_trav.odometry import Drift, Odometry
from online_trav.sources import open_source
from online_trav.sources.synthetic.source import SyntheticSource


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("source")
    parser.add_argument("--start", type=int, default=0)
    parser.add_argument("--stop", type=int, default=None)
    parser.add_argument("--config", default=None)
    parser.add_argument("--set", dest="sets", action="append", default=[])
    args = parser.parse_args()
    cfg = load_config(args.config, args.sets)
    source = open_source(args.source, cfg, args.start, args.stop)
    if not source.has_poses:
        raise SystemExit(f"error: {args.source} has no ground-truth poses to compare with")
    odometry, drift = Odometry(cfg.odometry), Drift()
    if isinstance(source, SyntheticSource):  # the LiDAR alone: no image is rendered
        frames = (source.frame(index, camera=False) for index in source.indices())
    else:
        frames = iter(source)
    try:
        for frame in tqdm(frames, total=len(source), desc="odometry", unit="frame"):
            drift.add(odometry.update(frame), frame.gt_pose)
    finally:
        odometry.close()
    print(json.dumps({"source": args.source, **(drift.summary() or {})}, indent=1))


if __name__ == "__main__":
    main()
