"""The publishing guard: an update reaches the predictor only if it scores the newest
held-back frames no worse than the weights that score now.

After a warm start, encoder steps on a replay of 110 to 190 frames took a good model's tail
AUROC from 0.857 to 0.771. So the newest ``online.guard_frames`` labeled frames are held out
of training (they join it as newer frames push them out of the slice), and every candidate
(the weights a publish would post: an encoder step, or the head steps since the last
publish) is scored on them beside the published weights. The measure is PU-valid: the mean
of the AUROC of labeled positive cells against unlabeled cells over the slice and within
image rows; under labels drawn at random among traversable cells it rises and falls with
the true figures. A candidate below the published weights' figure (less
``online.guard_tolerance``) is rejected: the trainer goes back to the weights it had at the
last publish. Where frames carry ground truth (the synthetic world) each verdict also
records the true change, so a run shows how well the measure tracks it; ground truth never
decides.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F

from online_trav.eval.metrics import pair_auroc
from online_trav.model.torch_model import TravModel, blend, evaluating
from online_trav.online.adaptation import KINDS
from online_trav.online.features import CELLS, FEATURES, feature_record, grid_cells
from replay import ReplayMemory


@dataclass(frozen=True)
class Verdict:
    """One candidate judged: its figure and the published weights', on the same slice."""

    frame: int | None  # the newest frame pushed when it was judged
    kind: str  # "head" (heads changed) or "encoder" (the whole network)
    candidate: float | None
    published: float | None
    accepted: bool
    true_change: float | None  # candidate minus published on ground truth, where known
    anchor: float | None = None  # the warm start's figure on the slice, where there is one


def measure(scores: np.ndarray, cells: np.ndarray, positive: int, negative: int) -> float | None:
    """Mean of the pooled and within-row AUROC of ``positive`` against ``negative`` cells."""
    figures = [f for f in pair_auroc(scores, cells, positive, negative).values() if f is not None]
    return float(np.mean(figures)) if figures else None


@torch.no_grad()
def cell_scores(model: TravModel, features: torch.Tensor) -> np.ndarray:
    """The model's readout (B x h x w) of encoder features."""
    with evaluating(model):
        return model.readout(model.flow(features)[0]).cpu().numpy()


@torch.no_grad()
def with_local(model: TravModel, cells: np.ndarray, images: list[np.ndarray]) -> np.ndarray:
    """Cell scores (B x h x w) of stored frames blended with the model's local appearance
    score averaged over each cell, as the published score blends them (as they are without
    the branch): either kind of step changes the branch."""
    if model.local is None:
        return cells
    with evaluating(model):
        local = torch.sigmoid(model.local(model.prepare(images)))
    local = F.adaptive_avg_pool2d(local[:, None], cells.shape[-2:])[:, 0]
    return blend(torch.from_numpy(cells).to(local), local, model.cfg.local_share).cpu().numpy()


@torch.no_grad()
def encoded(model: TravModel, images: list[np.ndarray]) -> torch.Tensor:
    """Encoder features of stored frames (already at the working size)."""
    with evaluating(model):
        return model.encode(model.prepare(images))


class PublishGuard:
    """Holds back the slice, judges candidates, keeps the verdicts."""

    def __init__(
        self,
        replay: ReplayMemory,
        frames: int,
        tolerance: float,
        anchor: TravModel | None = None,
    ) -> None:
        """``anchor``: the warm start's weights. A candidate must then also be no worse
        than they are on the slice: comparing with the published weights alone let a long
        run drift by steps each within the tolerance (1000 unpaved frames: within-row 0.749
        at the end against 0.890 in its best 100-frame window)."""
        self.replay = replay
        self.anchor = anchor
        self._anchored: dict[int, np.ndarray] = {}  # frame id -> the anchor's scores
        self.frames = frames
        self.tolerance = tolerance
        replay.held_back = frames
        self.truth: dict[int, np.ndarray] = {}  # frame id -> ground-truth cells (diagnosis)
        self.verdicts: list[Verdict] = []
        self.frame_index: int | None = None  # set by the session as frames come
        self._published: tuple[int, dict[int, np.ndarray]] = (-1, {})  # version, id -> scores
        # the last encoder candidate's features of the slice, with the frames' masks
        self._encoded: tuple[list[int], torch.Tensor, list[np.ndarray]] | None = None
        self._judged: tuple[list[int], np.ndarray] | None = None  # the last candidate's scores

    def remember_truth(self, frame_id: int, cells: np.ndarray) -> None:
        """Ground-truth cells of a stored frame, to measure the guard by (never to decide)."""
        self.truth[frame_id] = cells
        if len(self.truth) > 4 * self.frames:  # the slice moves on; older ids never return
            for old in sorted(self.truth)[: len(self.truth) - 2 * self.frames]:
                del self.truth[old]

    def judge(
        self,
        kind: str,
        candidate: TravModel,
        published: TravModel,
        published_version: int,
        published_encoder: int,
    ) -> bool:
        """Whether ``candidate`` may replace ``published`` (version ``published_version``,
        whose encoder made the features cached at ``published_encoder``). A slice without
        both labeled and unlabeled cells cannot judge: the candidate passes."""
        self._encoded = self._judged = None
        ids = self.replay.newest(self.frames)
        derived = self.replay.derived_of(ids)
        stale = [i for i in ids if i not in derived or derived[i].version != published_encoder]
        whole = kind == "encoder" or candidate.local is not None  # needs every frame's image
        images = self.replay.items(ids if whole else stale)
        features = self._published_features(
            ids, stale, derived, images, published, published_encoder
        )
        ids = [i for i in ids if i in features and (not whole or i in images)]
        if not ids:
            return self._record(kind, None, None, None)
        grid = features[ids[0]].shape[-2:]
        cells = np.stack([self._cells(i, derived, images, grid) for i in ids])
        pub = self._published_scores(published, published_version, ids, features, images)
        anchored = self._anchor_scores(ids) if self.anchor is not None else None
        if kind == "encoder":
            fresh = encoded(candidate, [images[i].image for i in ids])
            self._encoded = (ids, fresh, [images[i].mask for i in ids])
            cand = cell_scores(candidate, fresh)
        else:
            cand = cell_scores(candidate, torch.cat([features[i] for i in ids]))
        # the local branch changes at either kind of step (the published and the anchor's
        # scores are blended once a frame, where they are kept)
        cand = with_local(candidate, cand, [images[i].image for i in ids] if whole else [])
        self._judged = (ids, cand)
        floor = None
        if anchored is not None:
            floor = measure(anchored, cells, 1, 0)
        change = self._true_change(ids, cand, pub, grid)
        return self._record(
            kind, measure(cand, cells, 1, 0), measure(pub, cells, 1, 0), change, floor
        )

    def _anchor_scores(self, ids: list[int]) -> np.ndarray | None:
        """The anchor's scores of the slice, each frame encoded once by it (None when a
        frame is gone since)."""
        new = [i for i in ids if i not in self._anchored]
        images = self.replay.items(new)
        new = [i for i in new if i in images]
        if new:
            frames = [images[i].image for i in new]
            scores = with_local(self.anchor, cell_scores(self.anchor, encoded(self.anchor, frames)),
                                frames)
            self._anchored.update(zip(new, scores, strict=True))
        for old in [i for i in self._anchored if i not in ids]:
            del self._anchored[old]
        if any(i not in self._anchored for i in ids):
            return None
        return np.stack([self._anchored[i] for i in ids])

    def published_as(self, version: int) -> None:
        """The candidate just judged was published as ``version``: its scores of the slice
        are the published weights' from now on (scoring the slice again with the local
        branch took half of each verdict's time)."""
        if self._judged is not None:
            ids, scores = self._judged
            self._published = (version, dict(zip(ids, scores, strict=True)))
            self._judged = None

    def adopt(self, encoder_version: int) -> int:
        """Store the features the last encoder candidate made of the slice as its frames'
        cached features: it was just published as encoder ``encoder_version``, so they are
        the published encoder's (the next head verdict would otherwise encode the slice
        anew, 0.3 s on 2 cores). Returns how many were stored."""
        if self._encoded is None:
            return 0
        ids, features, masks = self._encoded
        self._encoded = None
        records = (
            feature_record(f.cpu().numpy(), mask, encoder_version)
            for f, mask in zip(features, masks, strict=True)
        )
        return sum(self.replay.put_derived(i, r) for i, r in zip(ids, records, strict=True))

    def _published_features(
        self,
        ids: list[int],
        stale: list[int],
        derived: dict,
        images: dict,
        published: TravModel,
        encoder: int,
    ) -> dict[int, torch.Tensor]:
        """The slice's features by the published encoder: cached ones of its version, the
        ``stale`` others (none, or cached by an older one) encoded by it and kept; frames
        gone are left out."""
        features = {
            i: torch.from_numpy(derived[i].arrays[FEATURES]).float()[None]
            for i in ids
            if i not in stale
        }
        stale = [i for i in stale if i in images]
        if stale:
            fresh = encoded(published, [images[i].image for i in stale])
            features |= dict(zip(stale, fresh[:, None], strict=True))
            for i, f in zip(stale, fresh, strict=True):
                self.replay.put_derived(
                    i, feature_record(f.cpu().numpy(), images[i].mask, encoder)
                )
        return features

    def _true_change(
        self, ids: list[int], candidate: np.ndarray, published: np.ndarray, grid
    ) -> float | None:
        """Candidate minus published on ground truth, where every frame of the slice has it."""
        truth = [self.truth.get(i) for i in ids]
        if not all(t is not None and t.shape == tuple(grid) for t in truth):
            return None
        gt = np.stack(truth)
        true_c, true_p = measure(candidate, gt, 1, 0), measure(published, gt, 1, 0)
        return None if true_c is None or true_p is None else true_c - true_p

    def _cells(self, frame_id: int, derived: dict, images: dict, grid) -> np.ndarray:
        record = derived.get(frame_id)
        if record is not None and record.arrays[CELLS].shape == tuple(grid):
            return record.arrays[CELLS]
        return grid_cells(images[frame_id].mask, grid)

    def _published_scores(
        self, model: TravModel, version: int, ids: list[int], features: dict, images: dict
    ) -> np.ndarray:
        """The published weights' scores of the slice (blended with the local branch's, where
        there is one: ``images`` then holds every frame); a frame's are computed once a
        version."""
        if self._published[0] != version:
            self._published = (version, {})
        known = self._published[1]
        new = [i for i in ids if i not in known]
        if new:
            scores = cell_scores(model, torch.cat([features[i] for i in new]))
            frames = [images[i].image for i in new] if model.local is not None else []
            known.update(zip(new, with_local(model, scores, frames), strict=True))
        for old in [i for i in known if i not in ids]:
            del known[old]
        return np.stack([known[i] for i in ids])

    def _record(
        self,
        kind: str,
        candidate: float | None,
        published: float | None,
        change: float | None,
        anchor: float | None = None,
    ) -> bool:
        """A candidate passes unless it lies more than the tolerance below the published
        weights, or below the anchor's figure where there is one."""
        floors = [f for f in (published, anchor) if f is not None]
        accepted = candidate is None or not floors or candidate >= max(floors) - self.tolerance
        self.verdicts.append(
            Verdict(self.frame_index, kind, candidate, published, accepted, change, anchor)
        )
        return accepted

    def rejected(self, kind: str | None = None) -> int:
        return sum(not v.accepted and (kind is None or v.kind == kind) for v in self.verdicts)

    def summary(self) -> dict:
        """Counts by kind, the frames of rejections, and how the PU measure tracked the true
        change where ground truth was known: the share of verdicts whose sign agreed, their
        correlation, and the mean true change of accepted and rejected candidates."""
        out: dict = {"frames": self.frames, "tolerance": self.tolerance}
        for kind in KINDS:
            judged = [v for v in self.verdicts if v.kind == kind]
            out[kind] = {"judged": len(judged), "rejected": self.rejected(kind)}
        out["rejected_frames"] = [v.frame for v in self.verdicts if not v.accepted]
        known = [
            v for v in self.verdicts
            if v.true_change is not None and v.candidate is not None and v.published is not None
        ]
        pu = np.array([v.candidate - v.published for v in known])
        true = np.array([v.true_change for v in known])
        tracked: dict = {"verdicts": len(known)}
        if len(known) >= 2:
            moved = (pu != 0) & (true != 0)
            tracked["sign_agreement"] = (
                round(float(np.mean(np.sign(pu[moved]) == np.sign(true[moved]))), 3)
                if moved.any() else None
            )
            both_vary = pu.std() > 0 and true.std() > 0
            tracked["correlation"] = (
                round(float(np.corrcoef(pu, true)[0, 1]), 3) if both_vary else None
            )
            for name, flag in (("accepted", True), ("rejected", False)):
                chosen = [v.true_change for v in known if v.accepted is flag]
                tracked[f"true_change_{name}"] = (
                    round(float(np.mean(chosen)), 4) if chosen else None
                )
        out["tracking"] = tracked
        return out
