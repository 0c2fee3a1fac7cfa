"""The position-free AUROC of the prequential figures, exact, on a lattice of pixels.

The live loop cannot keep every pixel location of every frame of a window, so it samples one
pixel per cell of ``online.eval_location_grid``, the cell's centre. Each location is still
one pixel position, so any function of (row, column) still scores exactly 0.5. Mapping
every pixel of a cell onto one location instead (``LocationHistogram`` on a coarse grid)
lets the position inside the cell back in and pairs pixels of one frame: the 2-D position
prior fitted at full resolution on the synthetic world (300 frames of ``unpaved?seed=0``,
225 of ``unpaved,snowy,night@300?seed=1``) scored 0.521 and 0.518 on a 48 x 128 grid,
0.548 and 0.542 on 24 x 64 (32 bins), but exactly 0.5 sampled. On windows of a simulated
score map on those frames (position-free 0.60 and 0.74 at full resolution) the 24 x 64
lattice's figure was off the full-resolution one by at most 0.0011 on average, with a
spread of 0.0016 over 50-frame windows and 0.0032 over 20-frame ones (48 x 128: 0.0005 and
0.0015), against 0.006 to 0.016 between the windows themselves.

No score is binned: each frame is compared with the frames before it (``LocationPairs``),
so a readout whose scores sit in a narrow band, which equal bins tie, keeps its figure, and
bins placed at the first frames' scores cannot go stale while the model learns.
"""

from __future__ import annotations

import numpy as np

from online_trav.frames import IGNORE


def lattice(shape: tuple[int, int], grid: tuple[int, int]) -> np.ndarray:
    """The flat index of the pixel sampled for each location of ``grid`` in a frame of
    ``shape``: each cell's centre by relative position (a frame with fewer rows or columns
    than the grid repeats pixels, each still one position)."""
    (h, w), (rows, cols) = shape, grid
    row = ((2 * np.arange(rows) + 1) * h) // (2 * rows)
    col = ((2 * np.arange(cols) + 1) * w) // (2 * cols)
    return row[:, None] * w + col[None, :]


class LocationSampler:
    """A frame's pixels at the lattice of ``grid``: the score and class of one pixel per
    location, the same pixel position in every frame of one size."""

    def __init__(self, grid: tuple[int, int]) -> None:
        self.grid = (int(grid[0]), int(grid[1]))
        self.locations = self.grid[0] * self.grid[1]
        self._lattices: dict[tuple[int, int], np.ndarray] = {}

    def sample(self, score: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Scores (float32) and labels (int8: 1 traversable, 0 not, -1 ignored) at the
        lattice's locations."""
        pixels = self._lattices.get(gt.shape)
        if pixels is None:
            pixels = self._lattices[gt.shape] = lattice(gt.shape, self.grid).ravel()
        gt = np.take(gt, pixels)
        label = np.where(gt == IGNORE, -1, gt == 1).astype(np.int8)
        return np.take(score, pixels).astype(np.float32), label


class LocationPairs:
    """The exact position-free AUROC of a segment's frames and of its running windows.

    Each frame's sampled pixels (score, traversable or not, at each lattice location) are
    compared with those of the ``horizon`` frames before it, at once: each earlier frame
    gets the (traversable, not traversable) pairs it makes with this one at one location and
    how many of them this one ranks right (ties half). A window of ``n`` frames then adds the
    new frame's pairs with its last ``n - 1`` and drops those of the frame that leaves it, so
    no score is binned (a readout whose scores sit in a narrow band keeps its figure) and a
    frame costs one comparison with ``horizon`` frames, whatever the segment's length. The
    segment's own figure pools every pair of its frames at most ``horizon`` frames apart."""

    def __init__(self, windows: tuple[int, ...], locations: int) -> None:
        self.windows = windows
        self.horizon = max(windows)
        slots = self.horizon + 1  # the frames a window of ``horizon`` needs when one leaves
        self.locations = locations
        self.scores = np.zeros((slots, locations), np.float32)
        self.classes = np.zeros((2, slots, locations), np.float32)  # not traversable, traversable
        self.between = np.zeros((2, slots, slots))  # concordant, pairs of two frames' slots
        self.open = True
        self.frames = 0
        self.segment = np.zeros(2)  # concordant, pairs
        self.window_sums = np.zeros((len(windows), 2))

    def push(self, score: np.ndarray, label: np.ndarray) -> None:
        """A frame's ``LocationSampler.sample``."""
        if not self.open:
            raise ValueError("a closed segment takes no more frames")
        slot = self.frames % len(self.scores)
        neg, pos = (label == 0).astype(np.float32), (label == 1).astype(np.float32)
        # einsum, not BLAS: on 2 busy cores BLAS's threads made a 48 x 128 frame 14 ms, not 3
        order = np.sign(score[None, :] - self.scores)  # this frame's score above the other's
        pairs = np.einsum("jl,l->j", self.classes[0], pos)
        pairs += np.einsum("jl,l->j", self.classes[1], neg)
        ranked = np.einsum("jl,jl,l->j", self.classes[0], order, pos)
        ranked -= np.einsum("jl,jl,l->j", self.classes[1], order, neg)
        self.between[:, slot, :] = self.between[:, :, slot] = ((pairs + ranked) / 2, pairs)
        self.scores[slot], self.classes[0, slot], self.classes[1, slot] = score, neg, pos
        self.segment += self._with_last(slot, self.horizon)
        for index, frames in enumerate(self.windows):
            self.window_sums[index] += self._with_last(slot, frames - 1)
            if self.frames >= frames:  # the frame ``frames`` back leaves, with its pairs
                self.window_sums[index] -= self._with_last(slot, frames - 1, frames)
        self.frames += 1

    def close(self) -> None:
        """Let the kept frames go once the segment has ended: its figures stay."""
        self.open = False
        self.scores = np.zeros((0, self.locations), np.float32)
        self.classes = np.zeros((2, 0, self.locations), np.float32)
        self.between = np.zeros((2, 0, 0))

    def last_frames(self) -> tuple[np.ndarray, np.ndarray]:
        """The kept frames' scores and labels, oldest first: what ``restore`` takes back
        (none once closed)."""
        kept = min(self.frames, len(self.scores))
        slots = (self.frames - kept + np.arange(kept)) % max(len(self.scores), 1)
        neg, pos = self.classes[:, slots]
        return self.scores[slots], (2 * pos + neg - 1).astype(np.int8)

    def restore(
        self, frames: int, sums: np.ndarray, scores: np.ndarray, labels: np.ndarray
    ) -> None:
        """Back to a saved state: ``frames`` pushed, ``sums`` (the segment's then each
        window's concordant and pairs), the last frames' ``scores`` and ``labels``, which
        count the windows again (a closed segment's, without frames, are ``sums``')."""
        self.frames = frames - len(scores)  # the same slots as before
        for score, label in zip(scores, labels, strict=True):
            self.push(score, label)
        self.segment[:] = sums[0]
        if not len(scores):
            self.window_sums[:] = sums[1:]

    @property
    def sums(self) -> np.ndarray:
        """The segment's then each window's (concordant, pairs): what ``restore`` takes."""
        return np.vstack([self.segment, self.window_sums])

    def _with_last(self, slot: int, count: int, back: int = 0) -> np.ndarray:
        """(concordant, pairs) of the frame ``back`` frames before the one in ``slot`` with
        the ``count`` frames just before the one in ``slot`` (as many as the segment has)."""
        count = min(count, self.frames)
        size = len(self.scores)
        earlier = (slot - 1 - np.arange(count)) % size
        return self.between[:, (slot - back) % size, earlier].sum(axis=1)

    def filled(self, index: int) -> int:
        """Frames in window ``index``."""
        return min(self.frames, self.windows[index])

    def auroc(self, index: int | None = None) -> float | None:
        """Window ``index``'s position-free AUROC, or the segment's (None), or None while
        they hold no pair."""
        concordant, pairs = self.segment if index is None else self.window_sums[index]
        return float(concordant / pairs) if pairs else None
