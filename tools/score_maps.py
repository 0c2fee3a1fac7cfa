"""Score maps of several models on the same frames, one row a frame: the image, its ground
truth, then each model's score (turbo: red high; each model's scores stretched between its
lowest and highest over the frames shown, so a bank readout's band of cosines near 1 is
visible). What the figures cannot show: a map that looks the same on every frame is a
position prior, whatever its AUROC.

    python tools/score_maps.py "synthetic:unpaved?seed=1" --frames 30 120 210 \\
        --model ours=runs/offline/checkpoint.pt --model bound=runs/supervised/checkpoint.pt \\
        --out runs/maps/unpaved.png
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import cv2
import numpy as np

from online_trav.config import load_config
from online_trav.eval.score_images import mask_image, score_image, titled
from online_trav.learning.checkpoint import load_model
from online_trav.sources import open_source


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("source", help="source spec with ground truth")
    parser.add_argument("--frames", type=int, nargs="+", required=True, help="frame indices")
    parser.add_argument("--model", action="append", required=True, help="NAME=CHECKPOINT")
    parser.add_argument("--out", required=True, help="PNG to write")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    args = parser.parse_args()
    named = [m.partition("=") for m in args.model]
    if any(not sep or not path for _, sep, path in named):
        parser.error("--model takes NAME=CHECKPOINT")
    models = {name: load_model(path)[0] for name, _, path in named}
    config = load_config(None, args.overrides)
    source = open_source(args.source, config)
    frames = [source.read(i) for i in args.frames]
    scores = {n: np.stack([m.score(f.image)[0].numpy() for f in frames]) for n, m in models.items()}
    rows = []
    for k, frame in enumerate(frames):
        tiles = [titled(frame.image, f"frame {frame.index}")]
        if frame.gt_mask is not None:
            tiles.append(titled(mask_image(frame.gt_mask), "ground truth"))
        for name, s in scores.items():
            low, high = float(s.min()), float(s.max())
            stretched = (s[k] - low) / max(high - low, 1e-9)
            tiles.append(titled(score_image(stretched), f"{name} {low:.3f}-{high:.3f}"))
        rows.append(np.concatenate(tiles, axis=1))
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    if not cv2.imwrite(str(out), np.concatenate(rows, axis=0)[..., ::-1]):
        raise SystemExit(f"error: {out}: could not write the image")
    print(json.dumps({"out": str(out), "frames": args.frames, "models": list(models)}))


if __name__ == "__main__":
    main()
