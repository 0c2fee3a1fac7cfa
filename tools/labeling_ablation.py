"""Label figures: precision and recall of the positive pixels against ground
truth, with the filters on and with each switched off, in one pass over a source.

    python tools/labeling_ablation.py synthetic:snowy --stop 520 > ablation_snowy.json

Every variant gets the same frames and poses (odometry, or ``--poses gt``), so differences
are the filters' alone. Prints JSON.
"""

from __future__ import annotations

import argparse
import json

from online_trav.config import load_config
from online_trav.labeling import Labeler
from online_trav.labeling.run import LabelTally
from online_trav.odometry import Odometry
from online_trav.sources import open_source

VARIANTS = {
    "filters_on": [],
    "occlusion_off": ["labeling.occlusion.enabled=false"],
    "denoise_off": ["labeling.denoise.enabled=false"],
}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("source")
    parser.add_argument("--config", default=None)
    parser.add_argument("--set", action="append", default=[], help="dotted.key=value")
    parser.add_argument("--start", type=int, default=0)
    parser.add_argument("--stop", type=int, default=None)
    parser.add_argument("--poses", choices=["odometry", "gt"], default="odometry")
    args = parser.parse_args()

    base = load_config(args.config, args.set)
    source = open_source(args.source, base, args.start, args.stop)
    labelers = {n: Labeler(load_config(args.config, [*args.set, *o])) for n, o in VARIANTS.items()}
    tallies = {name: LabelTally() for name in VARIANTS}
    odometry = Odometry(base.odometry)
    for frame in source:
        pose = odometry.update(frame) if args.poses == "odometry" else frame.gt_pose
        for name, labeler in labelers.items():
            for labeled in labeler.push(frame, pose):
                tallies[name].add(labeled)
    for name, labeler in labelers.items():
        for labeled in labeler.flush():
            tallies[name].add(labeled)
    result = {"source": args.source, "poses": args.poses, "set": args.set}
    for name, tally in tallies.items():
        summary = tally.summary()
        summary.pop("empty_frames")
        result[name] = summary
    print(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
