"""Labeled frames into the replay memory, at the model's working size, with the encoder
features the predictor computed when it scored them (kept here until the label exists), so
that head steps need no encoder pass. A frame's features go in with its first label
(provisional when there is one); its final label replaces the provisional one and keeps
them, with its own cells."""

from __future__ import annotations

from online_trav.config import ModelConfig
from online_trav.frames import Frame, LabeledFrame
from online_trav.model.preprocess import mask_at, to_working_size
from online_trav.online.features import CELLS, feature_record, grid_cells
from online_trav.online.predictor import Scored
from online_trav.online.publish_guard import PublishGuard
from replay import ReplayItem, ReplayMemory


class ReplayWriter:
    def __init__(
        self,
        replay: ReplayMemory,
        model: ModelConfig,
        cache_features: bool,
        publish_guard: PublishGuard | None,
    ) -> None:
        """``cache_features``: keep scored frames' features (the fast path needs them);
        ``publish_guard``: given each stored frame's ground truth where the
        source has one."""
        self.replay = replay
        self.model = model
        self.cache_features = cache_features
        self.publish_guard = publish_guard
        self._pending: dict[int, Scored] = {}  # features of scored frames, until labeled
        # frames offered with a provisional label, until their final one
        self._provisional: set[int] = set()

    def scored(self, index: int, scored: Scored) -> None:
        """Frame ``index`` was scored: keep its features for its label."""
        if self.cache_features:
            self._pending[index] = scored

    def remember(self, labeled: list[LabeledFrame]) -> None:
        model = self.model
        for item in labeled:
            frame = item.frame
            image, mask = to_working_size(
                frame.image, item.pu_mask, model.image_height, model.output_stride
            )
            scored = self._pending.pop(frame.index, None)
            derived = None
            if scored is not None:
                derived = feature_record(scored.features, mask, scored.info.encoder_steps)
            frame_id = self.replay.insert(
                ReplayItem(
                    image=image,
                    mask=mask,
                    time=frame.time,
                    pose=item.pose,
                    sequence=frame.sequence,
                    condition=frame.condition,
                    frame_index=frame.index,
                    derived=derived,
                    provisional=item.provisional,
                ),
                # offered once already: what the memory did with it then stands
                replace_only=not item.provisional and frame.index in self._provisional,
            )
            if item.provisional:
                self._provisional.add(frame.index)
            else:
                self._provisional.discard(frame.index)
            self._remember_truth(frame_id, frame, derived, mask.shape)
        if labeled:  # frames the labeler passed over never get a label
            newest = labeled[-1].frame.index
            for index in [i for i in self._pending if i < newest]:
                del self._pending[index]

    def _remember_truth(
        self, frame_id: int | None, frame: Frame, derived, size: tuple[int, int]
    ) -> None:
        """A stored frame's ground truth at the feature grid, for the guard to measure how
        its verdicts track the true figures (sources with ground truth only); ``size``: the
        working size the frame was stored at."""
        guard = self.publish_guard
        if guard is None or frame_id is None or frame.gt_mask is None or derived is None:
            return
        gt = mask_at(frame.gt_mask, size)
        guard.remember_truth(frame_id, grid_cells(gt, derived.arrays[CELLS].shape))
