"""The labeler: PU masks from the vehicle's own future trajectory (paper, Sec. III-A).

``label_frame`` labels one frame from its scan and future poses (pure); ``Labeler`` is the
streaming form the session uses, built on the trajectory buffer. Bad input (no pose, no
calibration, an empty scan, a horizon that leaves the image) gives an empty or partial
label whose ``info["reason"]`` says why, never an exception.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from online_trav._open3d import import_open3d
from online_trav.config import Config, LabelingConfig
from online_trav.frames import IGNORE, Frame, LabeledFrame
from online_trav.labeling.buffer import Ready, TrajectoryBuffer
from online_trav.labeling.contacts import wheel_contacts
from online_trav.labeling.denoise import dror_keep
from online_trav.labeling.occlusion import Region, occluded, spherical
from online_trav.labeling.projection import blank_mask, draw_strips, strip_quads
from online_trav.labeling.segments import (
    FrameSegments,
    grow_to_ground,
    grow_to_segments,
    level_segments,
    lidar_pixels,
    trim_raised_segments,
)
from online_trav.odometry import implausible_step


@dataclass
class LabelDetail:
    """What the viewer shows of one label: contacts (A x M x 2 x 3, LiDAR frame), which of
    them survived occlusion filtering (A x M x 2) and the returns removed as noise (K x 3)."""

    contacts: np.ndarray
    visible: np.ndarray
    noise: np.ndarray


def _ms(start: float) -> float:
    return round((time.perf_counter() - start) * 1000.0, 3)


def _visibility(
    scan: np.ndarray, contacts: np.ndarray, config: LabelingConfig, info: dict
) -> tuple[np.ndarray, np.ndarray]:
    """Visible-contact mask (M,) and removed noise (K x 3): denoise the returns that could
    hide a contact, then test each contact against the rest. Fills counts and timings.
    Only contacts in the image are tested: the camera does not see the others either."""
    start = time.perf_counter()
    occ = config.occlusion
    c_sph = spherical(contacts)
    region = Region.around(c_sph, occ)
    idx, returns = region.select(scan)
    near = scan[idx, :3]
    info["examined_returns"] = len(idx)
    noise = np.empty((0, 3), dtype=np.float32)
    if config.denoise.enabled:
        t = time.perf_counter()
        keep = dror_keep(near, config.denoise)
        noise, returns = near[~keep, :3], returns[keep]
        info["timing_ms"]["denoise"] = _ms(t)
    info["denoised"] = len(noise)
    t = time.perf_counter()
    hidden = occluded(region.relative(c_sph), returns, region, occ)
    info["timing_ms"]["occlusion"] = _ms(t)
    info["timing_ms"]["select"] = round(_ms(start) - sum(info["timing_ms"].values()), 3)
    return ~hidden, noise


def empty_label(
    frame: Frame,
    T_world_lidar: np.ndarray | None,
    lab: LabelingConfig,
    future_poses: int = 0,
    reason: str | None = None,
) -> LabeledFrame:
    """A label without positives (ignore margins only), with zeroed counts and ``reason``."""
    if frame.calibration is not None:
        size = frame.calibration.image_size
    else:
        size = frame.image.shape[:2] if frame.image is not None else (0, 0)
    info: dict = {
        "index": frame.index,
        "future_poses": future_poses,
        "contacts": 0,
        "contacts_in_view": 0,
        "occluded": 0,
        "examined_returns": 0,
        "denoised": 0,
        "grown_pixels": 0,
        "ground_pixels": 0,
        "positive_pixels": 0,
        "positive_fraction": 0.0,
        "reason": reason,
        "timing_ms": {},
    }
    return LabeledFrame(frame, blank_mask(size, lab), T_world_lidar, info)


def _missing_input(
    frame: Frame,
    T_world_lidar: np.ndarray | None,
    future: np.ndarray,
    lab: LabelingConfig,
    min_future: int,
) -> str | None:
    """Why ``frame`` cannot be labelled at all (the first missing input), or None."""
    if frame.calibration is None:
        return "no camera calibration"
    if T_world_lidar is None:
        return "no pose for this frame"
    if len(future) < min_future:
        return f"fewer than {min_future} future poses"
    if lab.occlusion.enabled and not frame.has_scan:
        return "empty scan: occlusion cannot be checked"
    return None


def _contacts(
    frame: Frame, T_world_lidar: np.ndarray, future: np.ndarray, config: Config, info: dict
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The wheel contacts along the driven trajectory (A x M x 2 x 3), which of them
    (flattened) the camera sees and which are not occluded, and the returns removed as
    noise; fills the contact counts."""
    lab = config.labeling
    trajectory = np.concatenate([np.asarray(T_world_lidar, dtype=np.float64)[None], future])
    contacts = wheel_contacts(T_world_lidar, trajectory, config.vehicle, lab.axles)
    flat = contacts.reshape(-1, 3)
    info["contacts"] = len(flat)
    in_view = np.zeros(len(flat), dtype=bool)
    in_view[frame.calibration.project(flat)[2]] = True
    info["contacts_in_view"] = int(in_view.sum())
    visible = np.ones(len(flat), dtype=bool)
    noise = np.empty((0, 3), dtype=np.float32)
    if lab.occlusion.enabled and in_view.any():
        visible[in_view], noise = _visibility(frame.scan, flat[in_view], lab, info)
    info["occluded"] = int((~visible).sum())
    return contacts, in_view, visible, noise


def _grown(
    frame: Frame,
    mask: np.ndarray,
    kept: np.ndarray,
    lab: LabelingConfig,
    info: dict,
    segment_cache: dict[int, FrameSegments] | None,
) -> int:
    """Trim the strips in ``mask`` off the segments that stand above the plane of the kept
    contacts (K x 3), then grow them over the segments they mostly cover, told by where
    the returns project and which are raised; the pixels gained less those trimmed. A
    frame's ``FrameSegments`` are made once per ``segment_cache``."""
    start = time.perf_counter()
    cache = {} if segment_cache is None else segment_cache
    if frame.index not in cache:
        cache[frame.index] = FrameSegments.of(frame, lab.segments, lab.ground.row_bands)
    shared = cache[frame.index]
    ids, scan = shared.ids, shared.scan
    lidar = lidar_pixels(scan, mask.shape, kept, lab.segments.max_height_m)
    share = lab.segments.trim_raised_share
    trimmed = 0 if share is None else trim_raised_segments(mask, lidar, ids, share)
    info["trimmed_pixels"] = trimmed
    info["grown_pixels"] = grow_to_segments(frame.image, mask, lab.segments, lidar, ids)
    if lab.ground.enabled:
        level = level_segments(scan, kept, shared.pieces, lab.ground)
        info["ground_pixels"] = grow_to_ground(
            frame.image, mask, level, lidar, shared.pieces, lab.ground, lab.segments,
            shared.colours,
        )
    info["timing_ms"]["segments"] = _ms(start)
    return info["grown_pixels"] + info["ground_pixels"] - trimmed


def _no_positive_reason(in_view: np.ndarray, visible: np.ndarray) -> str:
    """Why a label whose contacts were found has no positive pixel."""
    if not in_view.any():
        return "the future trajectory leaves the image: no contact point in view"
    if not visible[in_view].any():
        return "every contact point in view is occluded"
    return "the strip between the visible contacts covers no pixel"


def label_frame(
    frame: Frame,
    T_world_lidar: np.ndarray | None,
    future: np.ndarray,
    config: Config,
    min_future: int = 1,
    detail: bool = False,
    segment_cache: dict[int, FrameSegments] | None = None,
) -> LabeledFrame:
    """Label ``frame`` from its own scan and the poses after it (F x 4 x 4, ``T_world_lidar``).

    Frames with fewer than ``min_future`` future poses get an empty label. ``info`` counts
    contact points (``contacts``, ``contacts_in_view``, ``occluded``), the returns near them
    (``examined_returns``) and those removed as noise (``denoised``), the pixels the strips
    gained from their image segments (``grown_pixels``), the positive pixels
    (``positive_pixels``, ``positive_fraction`` of the valid area), stage times in
    ``timing_ms``, and ``reason`` (None for a full label). With ``detail``,
    ``info["detail"]`` holds a ``LabelDetail`` for the viewer. ``segment_cache`` (frame
    index -> ``FrameSegments``) keeps what a frame's next label shares with this one.
    """
    lab = config.labeling
    future = np.asarray(future, dtype=np.float64).reshape(-1, 4, 4)
    labeled = empty_label(frame, T_world_lidar, lab, len(future))
    mask, info = labeled.pu_mask, labeled.info
    info["reason"] = _missing_input(frame, T_world_lidar, future, lab, min_future)
    if info["reason"] is not None:
        return labeled

    contacts, in_view, visible, noise = _contacts(frame, T_world_lidar, future, config, info)
    start = time.perf_counter()
    quads = strip_quads(contacts, visible.reshape(contacts.shape[:3]))
    positives = draw_strips(mask, frame.calibration, quads, lab.near_m)
    info["timing_ms"]["projection"] = _ms(start)
    if lab.segments.enabled and positives and frame.image is not None and frame.has_scan:
        kept = contacts.reshape(-1, 3)[visible & in_view]
        positives += _grown(frame, mask, kept, lab, info, segment_cache)
    valid = int((mask != IGNORE).sum())
    info["positive_pixels"] = positives
    info["positive_fraction"] = positives / valid if valid else 0.0
    if positives == 0:
        info["reason"] = _no_positive_reason(in_view, visible)
    if detail:
        info["detail"] = LabelDetail(contacts, visible.reshape(contacts.shape[:3]), noise)
    return labeled


class Labeler:
    """Streaming labeler: push frames with their poses, get labels once their horizon is
    driven (in order); ``flush`` at the end labels the rest from the future they have.

    With ``provisional`` (the online stream; offline label sets keep final labels only) and
    ``labeling.provisional_horizon`` in effect, a frame is also labelled, by ``label_frame``
    from the shorter future, once that many later frames exist: a ``provisional`` label,
    followed by its final one. A push returns the final labels before the provisional
    ones, each kind in frame order.

    A pose the odometry jumped to (``implausible_step``) would put wrong contacts into every
    label whose future holds it: that frame and the frames waiting for it get an empty
    label instead, counted in ``unlabeled_around_jumps`` (a provisional label made before
    the jump came is followed by that empty final one; none is made after it).
    """

    def __init__(
        self, config: Config, detail: bool = False, provisional: bool = False, stride: int = 1
    ) -> None:
        self.config = config
        self.stride = stride  # label the frames whose index is a multiple (the stream's)
        self.detail = detail
        self.provisional_horizon = config.labeling.provisional_frames if provisional else 0
        self.buffer = TrajectoryBuffer(config.labeling, self.provisional_horizon)
        self.unlabeled_around_jumps = 0
        self._segments: dict[int, FrameSegments] = {}  # of frames whose final label is to come
        self._last_posed: tuple[float, np.ndarray] | None = None
        if config.labeling.denoise.enabled:
            # now, not at the first label: the import takes 1.4 s and holds the GIL, which
            # stalled a live predictor for 766 ms and left 7 frames stale
            import_open3d()

    def push(self, frame: Frame, T_world_lidar: np.ndarray | None) -> list[LabeledFrame]:
        broken = self._jump(frame, T_world_lidar)
        return self._labels(self.buffer.push(frame, T_world_lidar, broken))

    def _labels(self, ready: list[Ready]) -> list[LabeledFrame]:
        """Labels of the ready frames whose index is a multiple of ``stride``: by index, not
        by count, so that a resumed stream labels the frames the first one would have."""
        return [self._label(r) for r in ready if r.frame.index % self.stride == 0]

    def _jump(self, frame: Frame, pose: np.ndarray | None) -> str | None:
        """Why the step from the previous pose to this one cannot be trusted, or None."""
        if pose is None:
            return None
        last, self._last_posed = self._last_posed, (frame.time, np.asarray(pose, np.float64))
        if last is None:
            return None
        step = implausible_step(
            np.linalg.inv(last[1]) @ self._last_posed[1], frame.time - last[0], self.config.odometry
        )
        return None if step is None else f"odometry jump at frame {frame.index}: {step}"

    def flush(self) -> list[LabeledFrame]:
        return self._labels(self.buffer.flush())

    def _label(self, ready: Ready) -> LabeledFrame:
        labeled = self._labeled(ready)
        if not ready.provisional:  # the frame's last label: its segments are not kept
            self._segments.pop(ready.frame.index, None)
        return labeled

    def _labeled(self, ready: Ready) -> LabeledFrame:
        if ready.broken is not None:
            self.unlabeled_around_jumps += 1
            return empty_label(
                ready.frame, ready.pose, self.config.labeling, len(ready.future), ready.broken
            )
        horizon = self.config.labeling.horizon
        min_future = 1 if ready.complete else self.config.labeling.flush_min_future
        labeled = label_frame(
            ready.frame, ready.pose, ready.future, self.config, min_future, self.detail,
            self._segments,
        )
        labeled.provisional = ready.provisional
        if not ready.complete and labeled.info["reason"] is None:
            labeled.info["reason"] = (
                f"partial: end of stream, {len(ready.future)} of {horizon} future poses"
            )
        return labeled
