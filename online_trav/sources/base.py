"""The one interface every reader implements, and the frame selection they share."""

from __future__ import annotations

import logging
from abc import ABC, abstractmethod
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

from online_trav.frames import Calibration, Frame

log = logging.getLogger(__name__)


class SourceError(ValueError):
    """A source cannot be opened at all (missing folder, calibration, bad spec)."""


class FrameError(ValueError):
    """One frame cannot be read; the message names the file and the problem."""


def expanded(scheme: str, target: str) -> Path:
    """The spec's path with ``~`` expanded; a ``~user`` that names no user, or a home that
    cannot be found (no HOME), is a SourceError naming the spec, not a RuntimeError."""
    try:
        return Path(target).expanduser()
    except RuntimeError as err:
        raise SourceError(f"{scheme}:{target}: cannot expand '~': {err}") from None


def existing_dir(scheme: str, target: str) -> Path:
    """The folder a spec names; a missing one is a SourceError naming the spec."""
    path = expanded(scheme, target)
    if not path.is_dir():
        raise SourceError(f"{scheme}:{target}: folder does not exist")
    return path


def rate_param(scheme: str, target: str, params: dict, default: float) -> float:
    """A spec's ``?rate=HZ`` (else ``default``): a positive, finite number. ``rate=0``
    ended in an IntegrityError traceback and ``rate=-1`` skipped every frame but one."""
    text = params.get("rate")
    if text is None:
        return default
    try:
        rate = float(text)
    except ValueError:
        rate = float("nan")
    if not 0 < rate < float("inf"):
        raise SourceError(f"{scheme}:{target}?rate={text}: the rate must be a positive Hz")
    return rate


@dataclass
class Selection:
    """Frame indices to read: ``range(start, stop, stride)`` clipped to the source."""

    start: int = 0
    stop: int | None = None
    stride: int = 1

    def __post_init__(self) -> None:
        if self.start < 0:
            raise SourceError(f"--start must be >= 0, got {self.start}")
        if self.stop is not None and self.stop <= self.start:
            raise SourceError(
                f"--stop ({self.stop}) must be above --start ({self.start}): the range holds"
                " no frame"
            )
        if self.stride < 1:
            raise SourceError(f"--stride must be >= 1, got {self.stride}")

    def indices(self, total: int) -> range:
        stop = total if self.stop is None else min(self.stop, total)
        return range(min(self.start, stop), stop, self.stride)

    def check_within(self, spec: str, total: int) -> None:
        """A selection past the source's end is an error before anything is written: a
        stream of a 78-frame drive from --start 100 wrote an empty run."""
        if self.indices(total):
            return
        if not total:
            raise SourceError(f"{spec}: the source holds no frame")
        raise SourceError(
            f"{spec}: --start {self.start} is past its last frame ({total} frames, 0 to"
            f" {total - 1}); give a --start below {total}"
        )


@dataclass
class SkipLog:
    """Frames a stream skipped, with the reason of each (for warnings and the summary)."""

    reasons: dict[int, str] = field(default_factory=dict)

    def add(self, index: int, reason: str) -> None:
        self.reasons[index] = reason
        log.warning("skipping frame %d: %s", index, reason)

    @property
    def count(self) -> int:
        return len(self.reasons)


class Source(ABC):
    """A time-ordered sequence of frames.

    Subclasses give the raw length and ``read(i)`` for raw index ``i``; this class applies the
    selection and, in ``frames(skip_bad=True)``, turns a bad frame into a warning and a count.
    """

    spec: str = ""
    rate_hz: float = 10.0
    has_lidar: bool = False
    has_ground_truth: bool = False
    has_poses: bool = False

    def __init__(self, selection: Selection | None = None) -> None:
        self.selection = selection or Selection()
        self.skipped = SkipLog()

    @abstractmethod
    def raw_length(self) -> int:
        """Number of frames in the whole recording, before selection."""

    @abstractmethod
    def read(self, index: int) -> Frame:
        """Frame at raw index ``index``; raises FrameError naming the file on bad data."""

    _calibration: Calibration | None = None

    @property
    def calibration(self) -> Calibration | None:
        """The calibration shared by all frames, when there is one (readers set
        ``_calibration`` when they open; computed ones override this)."""
        return self._calibration

    @property
    def image_size(self) -> tuple[int, int] | None:
        """(height, width) of the images."""
        calib = self.calibration
        return calib.image_size if calib is not None else None

    def ground_truth_on_ground(self):
        """What is traversable at each place of the ground (a callable of N x 2 points of
        the odometry frame giving 1 / 0 / 255 codes, ``mapping.truth.GroundTruthOnGround``),
        for the map's figures; None for sources that know it only in their images."""
        return None

    @property
    def labeler(self) -> str:
        """Where labels come from: ``lidar`` (the trajectory) or ``corridor`` (the fixed
        driving corridor of image-only sources), so a summary can say which."""
        return "lidar" if self.has_lidar else "corridor"

    def indices(self) -> range:
        return self.selection.indices(self.raw_length())

    def __len__(self) -> int:
        return len(self.indices())

    def records(self, indices: range | list[int]) -> Iterator[tuple[int, Frame | FrameError]]:
        """Each index with its frame or the error reading it; streaming readers override this
        to read many frames in one pass."""
        for i in indices:
            try:
                yield i, self.read(i)
            except FrameError as exc:
                yield i, exc

    def frames(self, skip_bad: bool = True) -> Iterator[Frame]:
        """Selected frames in time order; bad frames are skipped and counted, or raise."""
        last_time = None
        for i, frame in self.records(self.indices()):
            if isinstance(frame, Frame) and last_time is not None and frame.time <= last_time:
                frame = FrameError(
                    f"{self.spec} frame {i}: timestamp {frame.time:.6f} s is not after the"
                    f" previous frame's {last_time:.6f} s (out of order)"
                )
            if isinstance(frame, FrameError):
                if not skip_bad:
                    raise frame
                self.skipped.add(i, str(frame))
                continue
            last_time = frame.time
            yield frame

    def __iter__(self) -> Iterator[Frame]:
        return self.frames()

    def info(self) -> dict:
        """What `online-trav info` prints: frames, rate, sensors, calibration."""
        size = self.image_size
        calib = self.calibration
        return {
            "source": self.spec,
            "frames": len(self),
            "total_frames": self.raw_length(),
            "rate_hz": self.rate_hz,
            "image_size": [size[1], size[0]] if size else None,
            "has_lidar": self.has_lidar,
            "labeler": self.labeler,
            "has_poses": self.has_poses,
            "has_ground_truth": self.has_ground_truth,
            "calibration": calib.summary() if calib is not None else None,
        }
