"""A label set on disk: the hand-over from a labeler to the offline trainer.

Layout (one name ``NNNNNN`` per frame, the frame's source index, six digits):

    DIR/images/NNNNNN.png   RGB image
    DIR/labels/NNNNNN.png   PU mask: 1 positive, 0 unlabeled, 255 ignore
    DIR/gt/NNNNNN.png       optional ground truth: 1 traversable, 0 not, 255 ignore
    DIR/poses.txt           optional: ``NNNNNN`` and the 12 row-major numbers of the 3 x 4
                            top of T_world_lidar, one frame per line
    DIR/summary.json        ``per_frame``: index, time, condition, positive fraction and
                            info of each frame; plus what the writer adds at the top level
                            (source, labeler settings, overall figures)
"""

from __future__ import annotations

import shutil
from collections.abc import Iterable, Iterator
from pathlib import Path

import cv2
import numpy as np
import torch
from torch.utils.data import Dataset

from online_trav.config import ModelConfig
from online_trav.files import read_json, write_json, write_text
from online_trav.frames import IGNORE, Frame, LabeledFrame
from online_trav.model.preprocess import to_working_size
from online_trav.ownership import LABEL_SET
from online_trav.sources.io import read_image, read_mask

PU_CODES = (0, 1, IGNORE)
ENTRIES = ("images", "labels", "gt", "poses.txt", "summary.json")  # what a label set holds


def _name(index: int) -> str:
    return f"{index:06d}"


def _write_png(path: Path, array: np.ndarray) -> None:
    if not cv2.imwrite(str(path), array):
        raise OSError(f"{path}: could not write the image (a full disk?)")


class LabelSetWriter:
    """Writes labeled frames one by one; ``close`` writes poses.txt and summary.json."""

    def __init__(self, root: str | Path, meta: dict | None = None):
        self.root = Path(root)
        for sub in ("images", "labels"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        self.meta = dict(meta or {})
        self.entries: list[dict] = []
        self.poses: list[str] = []

    def add(self, labeled: LabeledFrame) -> None:
        frame, mask = labeled.frame, np.asarray(labeled.pu_mask)
        if frame.image is None:
            raise ValueError(f"frame {frame.index}: a labeled frame needs its image")
        if mask.shape != frame.image.shape[:2] or not np.isin(mask, PU_CODES).all():
            raise ValueError(
                f"frame {frame.index}: PU mask of shape {mask.shape} must match the image"
                f" {frame.image.shape[:2]} and hold only 0, 1, 255"
            )
        name = _name(frame.index)
        _write_png(self.root / "images" / f"{name}.png", frame.image[..., ::-1])
        _write_png(self.root / "labels" / f"{name}.png", mask.astype(np.uint8))
        if frame.gt_mask is not None:
            (self.root / "gt").mkdir(exist_ok=True)
            _write_png(self.root / "gt" / f"{name}.png", frame.gt_mask.astype(np.uint8))
        if labeled.pose is not None:
            top = np.asarray(labeled.pose, dtype=np.float64)[:3].ravel()
            self.poses.append(name + " " + " ".join(f"{v:.9g}" for v in top))
        valid = mask != IGNORE
        self.entries.append(
            {
                "name": name,
                "index": frame.index,
                "time": frame.time,
                "condition": frame.condition,
                "sequence": frame.sequence,
                "positive_fraction": float((mask == 1).sum() / max(1, valid.sum())),
                "info": labeled.info,
            }
        )

    def close(self) -> dict:
        if self.poses:
            write_text(self.root / "poses.txt", "\n".join(self.poses) + "\n")
        summary = {**self.meta, "count": len(self.entries), "per_frame": self.entries}
        write_json(self.root / "summary.json", summary, indent=1, default=str)
        return summary

    def __enter__(self) -> LabelSetWriter:
        return self

    def __exit__(self, exc_type, *exc) -> None:
        if exc_type is None:  # a set cut short gets no summary: it is no label set
            self.close()


def remove_label_set(root: Path) -> None:
    """Remove what a label set holds from ``root`` (what ``label --overwrite`` replaces,
    and what a failed ``label`` wrote), leaving anything else there."""
    if not root.is_dir():
        return
    for path in root.iterdir():
        if not LABEL_SET.writes(path.name):
            continue
        if path.is_dir():
            shutil.rmtree(path)
        else:
            path.unlink()


def write_labelset(root: str | Path, frames: Iterable[LabeledFrame], meta: dict | None = None):
    """Write all ``frames`` to ``root``; returns the summary."""
    writer = LabelSetWriter(root, meta)
    for labeled in frames:
        writer.add(labeled)
    return writer.close()


class LabelSet:
    """A label set read back: names in order, per-frame summary entries and poses."""

    def __init__(self, root: str | Path):
        self.root = Path(root)
        summary_path = self.root / "summary.json"
        if not summary_path.is_file():
            raise FileNotFoundError(f"label set {self.root}: summary.json is missing")
        self.summary = read_json(summary_path)
        self.entries = {e["name"]: e for e in self.summary.get("per_frame", [])}
        self.names = sorted(p.stem for p in (self.root / "labels").glob("*.png"))
        if not self.names:
            raise FileNotFoundError(f"label set {self.root}: labels/ holds no masks")
        unlisted = [n for n in self.names if n not in self.entries]
        if unlisted:
            raise ValueError(
                f"label set {self.root}: {len(unlisted)} of {len(self.names)} masks are not"
                f" listed in summary.json ({', '.join(unlisted[:3])}, ...): two sets mixed?"
            )
        missing = [n for n in self.names if not (self.root / "images" / f"{n}.png").is_file()]
        if missing:
            raise FileNotFoundError(f"label set {self.root}: no image for labels {missing[:5]}")
        self.poses = self._read_poses(self.root / "poses.txt")

    @property
    def labeler(self) -> str:
        """Where the labels came from: ``lidar`` or ``corridor``; sets written without the
        overall figures say it per frame."""
        if "labeler" in self.summary:
            return self.summary["labeler"]
        frames = [e.get("info", {}).get("labeler") for e in self.entries.values()]
        return "corridor" if frames and all(f == "corridor" for f in frames) else "lidar"

    @staticmethod
    def _read_poses(path: Path) -> dict[str, np.ndarray]:
        poses: dict[str, np.ndarray] = {}
        if not path.is_file():
            return poses
        for number, line in enumerate(path.read_text().splitlines(), 1):
            parts = line.split()
            if not parts:
                continue
            if len(parts) != 13:
                raise ValueError(f"{path}:{number}: expected a name and 12 numbers")
            pose = np.eye(4)
            pose[:3] = np.array(parts[1:], dtype=np.float64).reshape(3, 4)
            poses[parts[0]] = pose
        return poses

    def __len__(self) -> int:
        return len(self.names)

    def image(self, i: int) -> np.ndarray:
        return read_image(self.root / "images" / f"{self.names[i]}.png")

    def label(self, i: int) -> np.ndarray:
        return read_mask(self.root / "labels" / f"{self.names[i]}.png")

    def gt(self, i: int) -> np.ndarray | None:
        path = self.root / "gt" / f"{self.names[i]}.png"
        return read_mask(path) if path.is_file() else None

    def frame(self, i: int) -> Frame:
        """The i-th frame with image, ground truth (if any), condition and time."""
        name = self.names[i]
        entry = self.entries.get(name, {})
        return Frame(
            index=int(entry.get("index", int(name))),
            time=float(entry.get("time", i)),
            image=self.image(i),
            gt_mask=self.gt(i),
            gt_pose=self.poses.get(name),
            condition=entry.get("condition"),
            sequence=entry.get("sequence", ""),
        )

    def frames(self) -> Iterator[Frame]:
        return (self.frame(i) for i in range(len(self)))


class LabelSetDataset(Dataset):
    """(image 3 x h x w float in [0, 1], mask h x w uint8) at the model's working size: the
    PU label, or with ``ground_truth`` the gt mask (the supervised upper bound's target)."""

    def __init__(self, root: str | Path, cfg: ModelConfig, ground_truth: bool = False):
        self.labels = LabelSet(root)
        self.cfg = cfg
        self.ground_truth = ground_truth
        if ground_truth:
            gt = self.labels.root / "gt"
            missing = [n for n in self.labels.names if not (gt / f"{n}.png").is_file()]
            if missing:
                raise FileNotFoundError(
                    f"label set {self.labels.root}: no ground truth (gt/) for frames"
                    f" {missing[:5]}; supervised training needs a source with masks"
                )

    def __len__(self) -> int:
        return len(self.labels)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        image = self.labels.image(i)
        mask = self.labels.gt(i) if self.ground_truth else self.labels.label(i)
        if mask.shape != image.shape[:2]:
            raise ValueError(
                f"label set {self.labels.root} frame {self.labels.names[i]}: mask {mask.shape}"
                f" and image {image.shape[:2]} differ in size"
            )
        image, mask = to_working_size(image, mask, self.cfg.image_height, self.cfg.output_stride)
        x = torch.from_numpy(image).permute(2, 0, 1).float() / 255.0
        return x, torch.from_numpy(mask)
