"""Provisional labels against final ones, on a source with ground truth.

    python tools/provisional_labels.py synthetic:unpaved synthetic:snowy synthetic:night \
        --stop 300 --horizons 10 20 40

One odometry pass per source; for each provisional horizon a streaming ``Labeler`` with
that ``labeling.provisional_horizon`` (as ``stream`` has it), and its final labels at the
full ``labeling.horizon``. Both are compared on the same frames: those whose full horizon
was driven before the end (no flushed, partial label). Per kind: precision of the positive
pixels against ground truth (``LabelTally``, as ``label`` and tools/labeling_ablation.py
count it), recall, positive pixels per frame (coverage, empty labels included), frames with
any positive, and the mean positive fraction of the valid area. Prints JSON.
"""

from __future__ import annotations

import argparse
import json

from online_trav.config import load_config
from online_trav.labeling import Labeler
from online_trav.labeling.run import LabelTally
from online_trav.odometry import Odometry
from online_trav.sources import open_source

KEYS = ("precision", "recall", "positive_fraction")


def figures(tally: LabelTally, frames: int) -> dict:
    summary = tally.summary()
    out = {k: None if summary[k] is None else round(summary[k], 4) for k in KEYS}
    out["positive_pixels_per_frame"] = round(summary["positive_pixels"] / max(1, frames), 1)
    out["frames_with_positives"] = summary["frames"]
    return out


def compare(spec: str, args: argparse.Namespace) -> dict:
    base = load_config(args.config, args.set)
    labelers = {
        h: Labeler(load_config(args.config, [*args.set, f"labeling.provisional_horizon={h}"]),
                   provisional=True)
        for h in args.horizons
    }
    for h, labeler in labelers.items():
        if labeler.provisional_horizon != h:
            raise SystemExit(f"provisional horizon {h} is not below labeling.horizon")
    odometry = Odometry(base.odometry)
    source = open_source(spec, base, args.start, args.stop)
    provisional: dict[int, dict] = {h: {} for h in args.horizons}
    final: dict = {}
    frames = 0
    for frame in source:
        frames += 1
        pose = odometry.update(frame) if args.poses == "odometry" else frame.gt_pose
        for h, labeler in labelers.items():
            for labeled in labeler.push(frame, pose):
                labeled.info.pop("detail", None)
                if labeled.provisional:
                    provisional[h][labeled.frame.index] = labeled
                elif h == args.horizons[0]:  # the finals are the same in every labeler
                    final[labeled.frame.index] = labeled
    compared = sorted(final)  # the flush is left out: its labels are partial
    result = {"source": spec, "frames": frames, "compared_frames": len(compared),
              "horizon": base.labeling.horizon, "poses": args.poses}
    tally = LabelTally()
    for i in compared:
        tally.add(final[i])
    result["final"] = figures(tally, len(compared))
    for h in args.horizons:
        tally = LabelTally()
        for i in compared:
            tally.add(provisional[h][i])
        result[f"provisional_{h}"] = figures(tally, len(compared))
    return result


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("sources", nargs="+")
    parser.add_argument("--config", default=None)
    parser.add_argument("--set", action="append", default=[], help="dotted.key=value")
    parser.add_argument("--start", type=int, default=0)
    parser.add_argument("--stop", type=int, default=300)
    parser.add_argument("--horizons", type=int, nargs="+", default=[10, 20, 40])
    parser.add_argument("--poses", choices=["odometry", "gt"], default="odometry")
    args = parser.parse_args()
    print(json.dumps([compare(spec, args) for spec in args.sources], indent=1))


if __name__ == "__main__":
    main()
