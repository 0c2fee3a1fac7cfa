"""What a synthetic label set teaches: the share of each ground material among its positive
label pixels and among the ground truth's traversable pixels: whether the world is a fair test bed.

    python tools/material_shares.py LABELS [--config FILE] > shares.json

A label set made from ``synthetic:...`` names its source in summary.json; each labeled
frame's camera rays are cast again (no shading) to find the material under every pixel.
A material that is traversable in the ground truth but absent from the labels cannot be
learned from them. Prints JSON.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from tqdm import tqdm

from online_trav.config import load_config
from online_trav.labelset import LabelSet
from online_trav.sources import open_source
from online_trav.sources.synthetic import materials as mat


def material_shares(labels: LabelSet, config) -> dict:
    spec = labels.summary.get("source", "")
    if not spec.startswith("synthetic:"):
        raise SystemExit(f"error: {labels.root} was made from {spec!r}, not a synthetic source")
    source = open_source(spec, config)
    positive = np.zeros(256, np.int64)
    traversable = np.zeros(256, np.int64)
    for i in tqdm(range(len(labels)), desc="materials", unit="frame"):
        index = labels.frame(i).index
        materials = source.material_map(index)
        positive += np.bincount(materials[labels.label(i) == 1], minlength=256)
        gt = labels.gt(i)
        if gt is not None:
            traversable += np.bincount(materials[gt == 1], minlength=256)

    def shares(counts: np.ndarray) -> dict[str, float]:
        total = max(int(counts.sum()), 1)
        return {n: round(float(counts[mat.ID[n]]) / total, 4) for n in mat.GROUND}

    return {
        "labels": str(labels.root),
        "source": spec,
        "frames": len(labels),
        "positive_label_pixels": shares(positive),
        "gt_traversable_pixels": shares(traversable),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("labels")
    parser.add_argument("--config", default=None)
    parser.add_argument("--set", action="append", default=[], help="dotted.key=value")
    args = parser.parse_args()
    config = load_config(args.config, args.set)
    print(json.dumps(material_shares(LabelSet(args.labels), config), indent=2))


if __name__ == "__main__":
    main()
