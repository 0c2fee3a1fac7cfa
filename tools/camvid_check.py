"""CamVid acceptance check: corridor labels of the first frames, offline training,
evaluation on the remaining frames against the human masks, next to the supervised upper
bound (the same network trained on the human masks of the same frames) and three scores of
position alone: the row prior, the 2-D position prior fitted on the test frames and the
label-position prior of the corridor labels (a corridor is drawn at one place in every
frame, so its labels are the most positional of all). AUROC, within-row AUROC (the row
prior's is 0.5), position-free AUROC (every prior's is 0.5), MaxF and AP.

    python tools/camvid_check.py ../shared/data/camvid_0016E5 --out runs/camvid [--set k=v]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from online_trav.config import load_config
from online_trav.eval.evaluate import evaluate_model
from online_trav.experiments.compare import format_evaluation
from online_trav.experiments.training_labels import label_masks_of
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
    ev = evaluate_model(
        training["checkpoint"], test, config, reference=bound["checkpoint"],
        label_masks=label_masks_of(labels),
    )
    result = {"train": training, "supervised": bound, "eval": ev}
    (out / "summary.json").write_text(json.dumps(result, indent=2))
    print(format_evaluation(ev, reference="supervised"))


if __name__ == "__main__":
    main()
