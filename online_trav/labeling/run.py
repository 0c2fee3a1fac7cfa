"""``online-trav label SOURCE --out DIR``: a whole source labelled into a label set on disk.

Poses come from LiDAR odometry; sources without LiDAR fall back to corridor labels
(``labeler`` in the summary says which; frames left unlabeled around an odometry jump are
counted in ``unlabeled_around_jumps``). Frames
whose label is empty are not written as images but listed, with their reason, in
``summary.json``, which holds the overall figures at the top level (``frames``,
``positive_fraction``, ``precision``, ``recall``, ``odometry_drift`` against ground-truth
poses, ``hazard_pixels`` (positives on hazards, where the source marks them), ...) and the
per-frame entries (``per_frame``).
"""

from __future__ import annotations

from collections import Counter
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from online_trav.config import Config
from online_trav.frames import IGNORE, LabeledFrame
from online_trav.labeling import corridor
from online_trav.labeling.labeler import Labeler
from online_trav.labeling.metrics import positive_counts, precision_recall
from online_trav.labeling.projection import POSITIVE
from online_trav.labelset import LabelSetWriter
from online_trav.odometry import Drift, Odometry
from online_trav.sources.base import Source
from online_trav.stub_viewer import NoViewer

if TYPE_CHECKING:
    from online_trav.viz import Viewer

COUNT_KEYS = ("occluded", "denoised", "grown_pixels", "ground_pixels")


class LabelTally:
    """Overall figures of a labelling run, accumulated frame by frame."""

    def __init__(self) -> None:
        self.frames = 0
        self.fraction_sum = 0.0
        self.positives = 0
        self.tp = self.fp = self.fn = 0
        self.counts: Counter[str] = Counter()
        self.empty: dict[int, str] = {}
        self.hazard_pixels: int | None = None  # positives on hazards, where frames mark them

    def add(self, labeled: LabeledFrame) -> bool:
        """Count one label (adding its precision and recall to its info); True when it has
        positive pixels and belongs in the label set."""
        info, gt = labeled.info, labeled.frame.gt_mask
        if gt is not None:
            tp, fp, fn = positive_counts(labeled.pu_mask, gt)
            self.tp, self.fp, self.fn = self.tp + tp, self.fp + fp, self.fn + fn
            info["precision"], info["recall"] = precision_recall(tp, fp, fn)
        hazards = labeled.frame.gt_hazards
        if hazards is not None:
            on = int(np.count_nonzero((labeled.pu_mask == POSITIVE) & (hazards > 0)))
            self.hazard_pixels = (self.hazard_pixels or 0) + on
        self.counts.update({key: info.get(key, 0) for key in COUNT_KEYS})
        mask = labeled.pu_mask
        positives = int(np.count_nonzero(mask == POSITIVE))
        if not positives or labeled.frame.image is None:
            reason = info.get("reason") or ("no image" if positives else "no positive pixel")
            self.empty[labeled.frame.index] = reason
            return False
        self.frames += 1
        self.positives += positives
        self.fraction_sum += positives / np.count_nonzero(mask != IGNORE)
        return True

    def summary(self) -> dict:
        precision, recall = precision_recall(self.tp, self.fp, self.fn)
        return {
            "frames": self.frames,
            "positive_fraction": self.fraction_sum / self.frames if self.frames else 0.0,
            "precision": precision,
            "recall": recall,
            "positive_pixels": self.positives,
            **dict(self.counts),
            "empty": len(self.empty),
            "empty_reasons": dict(Counter(self.empty.values())),
            "empty_frames": {str(k): v for k, v in self.empty.items()},
            **({} if self.hazard_pixels is None else {"hazard_pixels": self.hazard_pixels}),
        }


def label_source(
    source: Source, config: Config, out_dir: str | Path, viz: Viewer | NoViewer | None = None
) -> dict:
    """Label every frame of ``source`` into ``out_dir`` (images/, labels/, gt/, poses.txt,
    summary.json); returns the overall figures (keys ``frames``, ``positive_fraction``,
    ``precision``, ``recall``, filtered and denoised counts, empty frames and reasons)."""
    viz = viz or NoViewer()
    tally = LabelTally()
    meta = {"source": source.spec, "labeling": config.labeling.model_dump()}
    with LabelSetWriter(out_dir, meta) as writer:

        def emit(labeled: LabeledFrame) -> None:
            viz.log_label(labeled)
            labeled.info.pop("detail", None)
            if tally.add(labeled):
                writer.add(labeled)

        frames = tqdm(source, total=len(source), desc="label", unit="frame")
        if source.has_lidar:
            odometry = Odometry(config.odometry)
            drift = Drift()
            labeler = Labeler(config, detail=viz.enabled, provisional=False)  # final labels only
            for frame in frames:
                pose = odometry.update(frame)
                drift.add(pose, frame.gt_pose)
                viz.log_frame(frame, pose)
                for labeled in labeler.push(frame, pose):
                    emit(labeled)
            for labeled in labeler.flush():
                emit(labeled)
            extra = {
                "odometry_jumps": odometry.jumps,
                "unlabeled_around_jumps": labeler.unlabeled_around_jumps,
                **({"odometry_drift": d} if (d := drift.summary()) else {}),
            }
        else:
            for frame in frames:
                emit(corridor.label_frame(frame, config.corridor))
            extra = {}
        overall = {
            "source": source.spec,
            **tally.summary(),
            "labeler": source.labeler,
            **extra,
            "skipped": source.skipped.count,
            "skipped_frames": {str(k): v for k, v in source.skipped.reasons.items()},
        }
        writer.meta.update(overall)
    return overall
