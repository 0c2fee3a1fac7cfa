"""The prequential figures of a run, kept on disk so that a killed stream resumes them.

A SIGKILL leaves no summary: without this file a resumed run's figures began at the
resume and the frames before it were lost. ``save`` writes every count the figures come
from (numpy arrays, no pickle, through a temporary file and a rename) with the index of
the last frame counted; the resumed session counts only frames after it, so a frame that
the killed process scored after the last save is scored again and counted once.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from online_trav.config import Config
from online_trav.eval.metrics import ScoreHistogram
from online_trav.eval.prequential import Prequential
from online_trav.files import replaced

STATE_NAME = "prequential.npz"
VERSION = 1


def save(prequential: Prequential, path: Path) -> None:
    """Write ``prequential``'s counts to ``path`` (atomically)."""
    arrays: dict[str, np.ndarray] = {}
    segments = []
    for i, seg in enumerate(prequential.segments):
        segments.append(
            {
                "condition": seg.condition,
                "start": seg.start,
                "end": seg.end,
                "frames": seg.frames,
                "best_tail_auroc": seg.best_tail_auroc,
                "best_tail_within_row_auroc": seg.best_tail_within_row_auroc,
            }
        )
        for name, hist in (("model", seg.model), ("prior", seg.prior)):
            arrays[f"{i}/{name}"] = np.stack([hist.pos, hist.neg])
        arrays[f"{i}/rows"] = np.stack([seg.rows.pos, seg.rows.neg])
        recent = list(seg.recent)
        arrays[f"{i}/recent"] = np.array(
            [[[h.pos, h.neg] for h in pair] for pair in recent], dtype=np.int64
        ).reshape(len(recent), 2, 2, prequential.window_bins)
        # the longer window's frames hold the shorter one's: the coarse counts are kept once
        longer = max(seg.row_windows, key=lambda w: w.frames)
        arrays[f"{i}/coarse"] = np.array(list(longer.queue), dtype=np.int32).reshape(
            len(longer.queue), 2, prequential.rows, prequential.window_row_bins
        )
    arrays["overall"] = np.stack([np.stack([h.pos, h.neg]) for h in prequential.overall])
    meta = {
        "version": VERSION,
        "rows": prequential.rows,
        "segments": segments,
        "series": prequential.series,
    }
    arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    with replaced(path, ".tmp.npz") as tmp:  # numpy adds .npz to a name without it
        np.savez(tmp, **arrays)


def load(config: Config, path: Path) -> Prequential:
    """The ``Prequential`` that ``save`` wrote; a ValueError names the file when it cannot
    be read or was made with other histogram sizes."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
        meta = json.loads(arrays.pop("meta").tobytes().decode())
    except (OSError, ValueError, KeyError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a prequential state ({exc}); remove it") from None
    prequential = Prequential(config)
    if meta.get("version") != VERSION:
        raise ValueError(f"{path}: version {meta.get('version')}, expected {VERSION}")
    sizes = {(k.rsplit("/", 1)[-1], a.shape[-1]) for k, a in arrays.items() if a.size}
    wanted = {
        "overall": prequential.bins,
        "model": prequential.bins,
        "prior": prequential.bins,
        "rows": prequential.row_bins,
        "recent": prequential.window_bins,
        "coarse": prequential.window_row_bins,
    }
    if any(wanted[name] != size for name, size in sizes):
        raise ValueError(
            f"{path}: made with other evaluation bins; remove it to start the figures anew"
        )
    prequential.rows = meta["rows"]
    prequential.series = meta["series"]
    for hist, (pos, neg) in zip(prequential.overall, arrays["overall"], strict=True):
        hist.add_counts(pos, neg)
    for i, info in enumerate(meta["segments"]):
        seg = prequential._segment(info["condition"], info["start"])
        seg.end, seg.frames = info["end"], info["frames"]
        seg.best_tail_auroc = info["best_tail_auroc"]
        seg.best_tail_within_row_auroc = info["best_tail_within_row_auroc"]
        seg.model.add_counts(*arrays[f"{i}/model"])
        seg.prior.add_counts(*arrays[f"{i}/prior"])
        if arrays[f"{i}/rows"].size:
            seg.rows.add_counts(*arrays[f"{i}/rows"])
        seg.recent.extend(tuple(_hist(c) for c in pair) for pair in arrays[f"{i}/recent"])
        for counts in arrays[f"{i}/coarse"]:  # each window keeps its own last frames
            for window in seg.row_windows:
                window.push(counts)
        prequential.segments.append(seg)
    return prequential


def last_frame(prequential: Prequential) -> int | None:
    """The index of the last frame counted, or None before the first."""
    return prequential.segments[-1].end if prequential.segments else None


def _hist(counts: np.ndarray) -> ScoreHistogram:
    hist = ScoreHistogram(counts.shape[-1])
    hist.add_counts(counts[0], counts[1])
    return hist

