"""CamVid acceptance check: corridor labels of the first frames, offline training,
evaluation on the remaining frames against the human masks, next to the row prior and the
supervised upper bound (the same network trained on the human masks of the same frames):
AUROC, within-row AUROC (the row prior's is 0.5), MaxF and AP.

    python tools/camvid_check.py ../shared/data/camvid_0016E5 --out runs/camvid [--set k=v]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from online_trav.config import load_config
from online_trav.eval.evaluate import evaluate_model
from online_trav.labeling.corridor import label_frame
from online_trav.labelset import write_labelset
from online_trav.learning.offline import train_offline
from online_trav.sources import open_source


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", help="CamVid folder with val/ and valannot/")
    parser.add_argument("--out", required=True)
    parser.add_argument("--config", default=None)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--train-frames", type=int, default=70)
    parser.add_argument("--resume", action="store_true")
    args = parser.parse_args()
    config = load_config(args.config, args.overrides)
    out = Path(args.out)
    spec = f"folder:{args.folder}"
    labels = out / "labels"
    if not (labels / "summary.json").is_file():
        train = open_source(spec, config, 0, args.train_frames)
        meta = {"source": spec, "labeler": "corridor"}
        write_labelset(labels, (label_frame(f, config.corridor) for f in train), meta)
    training = train_offline(labels, config, out / "run", resume=args.resume)
    bound = train_offline(
        labels, config, out / "supervised", resume=args.resume, supervised=True
    )
    test = open_source(spec, config, args.train_frames, None)
    ev = evaluate_model(training["checkpoint"], test, config, reference=bound["checkpoint"])
    result = {"train": training, "supervised": bound, "eval": ev}
    (out / "summary.json").write_text(json.dumps(result, indent=2))
    rows = (("model", ev), ("row prior", ev["reference"]), ("supervised", ev["reference_model"]))
    for name, m in rows:  # summary.json holds within_row_auroc at each level too
        print(
            f"{name:10s} AUROC {m['auroc']:.3f}  within-row {m['within_row_auroc']:.3f}"
            f"  MaxF {m['maxf']:.3f}  AP {m['ap']:.3f}"
        )


if __name__ == "__main__":
    main()
