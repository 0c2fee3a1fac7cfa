"""The prequential figures of a run, kept on disk so that a killed stream resumes them.

A SIGKILL leaves no summary: without this file a resumed run's figures began at the
resume and the frames before it were lost. ``save`` writes every count the figures come
from (numpy arrays, no pickle, through a temporary file and a rename) with the index of
the last frame counted; the resumed session counts only frames after it, so a frame that
the killed process scored after the last save is scored again and counted once. A state
saved before the position-free counts existed loads with them empty: they start at the
resume.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from online_trav.config import Config
from online_trav.eval.metrics import ScoreHistogram
from online_trav.eval.prequential import Prequential, Segment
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
                "best_tail_position_free_auroc": seg.best_tail_position_free_auroc,
                "location_frames": seg.locations.frames,
            }
        )
        for name, hist in (("model", seg.model), ("prior", seg.prior)):
            arrays[f"{i}/{name}"] = np.stack([hist.pos, hist.neg])
        arrays[f"{i}/rows"] = np.stack([seg.rows.pos, seg.rows.neg])
        # the longer window's frames hold the shorter one's: the coarse counts are kept once
        model, prior = max(seg.score_window, seg.score_tail, key=lambda w: w[0].frames)
        arrays[f"{i}/recent"] = np.array(  # (model, prior) x (positives, negatives)
            [[[m[1], m[0]], [p[1], p[0]]] for m, p in zip(model.queue, prior.queue, strict=True)],
            dtype=np.int64,
        ).reshape(len(model.queue), 2, 2, prequential.window_bins)
        longer = max(seg.row_windows, key=lambda w: w.frames)
        arrays[f"{i}/coarse"] = np.array(list(longer.queue), dtype=np.int32).reshape(
            len(longer.queue), 2, prequential.rows, prequential.window_row_bins
        )
        arrays |= _location_arrays(i, seg)
    arrays["overall"] = np.stack([np.stack([h.pos, h.neg]) for h in prequential.overall])
    meta = {
        "version": VERSION,
        "rows": prequential.rows,
        "location_grid": list(prequential.sampler.grid),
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
    _check_sizes(path, arrays, meta, prequential)
    prequential.rows = meta["rows"]
    prequential.series = meta["series"]
    for hist, (pos, neg) in zip(prequential.overall, arrays["overall"], strict=True):
        hist.add_counts(pos, neg)
    for i, info in enumerate(meta["segments"]):
        seg = prequential._segment(info["condition"], info["start"])
        seg.end, seg.frames = info["end"], info["frames"]
        seg.best_tail_auroc = info["best_tail_auroc"]
        seg.best_tail_within_row_auroc = info["best_tail_within_row_auroc"]
        seg.best_tail_position_free_auroc = info.get("best_tail_position_free_auroc")
        seg.model.add_counts(*arrays[f"{i}/model"])
        seg.prior.add_counts(*arrays[f"{i}/prior"])
        if arrays[f"{i}/rows"].size:
            seg.rows.add_counts(*arrays[f"{i}/rows"])
        for pair in arrays[f"{i}/recent"]:
            seg.add_scores(tuple(_hist(c) for c in pair))
        for counts in arrays[f"{i}/coarse"]:  # each window keeps its own last frames
            for window in seg.row_windows:
                window.push(counts)
        _load_locations(seg, arrays, info, i)
        prequential.segments.append(seg)
    for seg in prequential.segments[:-1]:  # ended: their figures stay, their frames go
        seg.locations.close()
    return prequential


def last_frame(prequential: Prequential) -> int | None:
    """The index of the last frame counted, or None before the first."""
    return prequential.segments[-1].end if prequential.segments else None


def _check_sizes(path: Path, arrays: dict, meta: dict, prequential: Prequential) -> None:
    """Refuse, naming the file, a state whose histograms have other sizes than the config's."""
    sampler = prequential.sampler
    wanted = {  # the trailing shape of each kind of array
        "overall": (prequential.bins,),
        "model": (prequential.bins,),
        "prior": (prequential.bins,),
        "rows": (prequential.row_bins,),
        "recent": (prequential.window_bins,),
        "coarse": (prequential.window_row_bins,),
        "location_sums": (2,),
        "location_scores": (sampler.locations,),
        "location_labels": (sampler.locations,),
    }
    shapes = {(k.rsplit("/", 1)[-1], a.shape) for k, a in arrays.items() if a.size}
    grid = meta.get("location_grid", list(sampler.grid))  # absent: an older state, none counted
    if grid != list(sampler.grid) or any(
        shape[-len(wanted[name]) :] != wanted[name] for name, shape in shapes
    ):
        raise ValueError(
            f"{path}: made with other evaluation bins or location grid; remove it to start"
            " the figures anew"
        )


def _location_arrays(i: int, seg: Segment) -> dict[str, np.ndarray]:
    """A segment's position-free sums, and the frames it keeps (the last segment's)."""
    scores, labels = seg.locations.last_frames()
    return {
        f"{i}/location_sums": seg.locations.sums,
        f"{i}/location_scores": scores,
        f"{i}/location_labels": labels,
    }


def _load_locations(seg: Segment, arrays: dict[str, np.ndarray], info: dict, i: int) -> None:
    """What ``_location_arrays`` wrote, where the state has it (one saved before the
    position-free figures existed starts them at the resume)."""
    sums = arrays.get(f"{i}/location_sums")
    if sums is None:
        return
    frames = info["location_frames"]
    seg.locations.restore(
        frames, sums, arrays[f"{i}/location_scores"], arrays[f"{i}/location_labels"]
    )


def _hist(counts: np.ndarray) -> ScoreHistogram:
    hist = ScoreHistogram(counts.shape[-1])
    hist.add_counts(counts[0], counts[1])
    return hist

