"""The rolling grid: a square of cells around the vehicle, in the odometry frame, that moves
with it without copying.

Cell ``(i, j)`` of the world covers x in [i, i + 1) * cell_m and y in [j, j + 1) * cell_m;
it is stored at ``(i mod n, j mod n)`` of two n x n arrays (the weight sum and the weighted
score sum), so a window moved by k cells along x reuses the k rows of storage that the
cells leaving it held: only those rows (and columns, along y) are cleared, and handed to
whoever evaluates them first. A cell no point fell into has weight 0 and reads NaN
(unknown).

Fusion: a running mean weighted per point, value = sum(w s) / sum(w); the caller chooses
w (``points.scored_points``: 1 / range). It never forgets within the window: a cell that
stays in view keeps every frame's points.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass
class Cells:
    """Known cells: world cell indices (N x 2) and fused scores (N,)."""

    ij: np.ndarray
    value: np.ndarray


class RollingGrid:
    """``n`` x ``n`` cells of ``cell_m``; ``lo`` is the world index of the window's first
    cell along x and y (None until the first ``follow``)."""

    def __init__(self, cell_m: float, n: int) -> None:
        self.cell_m = float(cell_m)
        self.n = int(n)
        self.weight = np.zeros((self.n, self.n), np.float32)
        self.total = np.zeros((self.n, self.n), np.float32)
        self.lo: np.ndarray | None = None

    def cell_of(self, xy: np.ndarray) -> np.ndarray:
        """World cell indices (N x 2, int64) of points (N x >=2)."""
        return np.floor(np.asarray(xy)[:, :2] / self.cell_m).astype(np.int64)

    def follow(self, xy: np.ndarray) -> Cells:
        """Centre the window on the position ``xy`` (2,); returns the known cells that left
        it (their storage is cleared for those that entered)."""
        centre = self.cell_of(np.asarray(xy, dtype=np.float64).reshape(1, -1))[0]
        lo = centre - self.n // 2
        if self.lo is None:
            self.lo = lo
            return _none()
        old = self.lo
        shift = lo - old
        if not shift.any():
            return _none()
        n = self.n
        if (np.abs(shift) >= n).any():  # jumped past the window: everything leaves
            left = self.known()
            self.weight[:] = 0
            self.total[:] = 0
            self.lo = lo
            return left
        rows = _leaving(old[0], shift[0], n)  # world x indices that leave
        cols = _leaving(old[1], shift[1], n)
        xs = np.arange(old[0], old[0] + n)
        ys = np.arange(old[1], old[1] + n)
        stay_x = xs[~np.isin(xs, rows)]
        parts = []
        if len(rows):  # whole rows leave, then the columns of the rows that stay
            parts.append(self._cells(rows, ys))
        if len(cols) and len(stay_x):
            parts.append(self._cells(stay_x, cols))
        left = Cells(
            np.concatenate([p.ij for p in parts]), np.concatenate([p.value for p in parts])
        )
        for store in (self.weight, self.total):
            store[rows % n, :] = 0
            store[:, cols % n] = 0
        self.lo = lo
        return left

    def _cells(self, xs: np.ndarray, ys: np.ndarray) -> Cells:
        """The known cells among the world indices ``xs`` x ``ys``."""
        ii, jj = np.meshgrid(xs, ys, indexing="ij")
        w = self.weight[ii % self.n, jj % self.n]
        known = w > 0
        value = self.total[ii % self.n, jj % self.n][known] / w[known]
        return Cells(np.stack([ii[known], jj[known]], 1), value)

    def add(self, xy: np.ndarray, score: np.ndarray, weight: np.ndarray) -> int:
        """Fuse points (N x >=2, odometry frame) with their scores and weights into the
        cells they fall in; points outside the window are left out. Returns those fused."""
        if self.lo is None:
            raise RuntimeError("the grid follows a position before points are added")
        ij = self.cell_of(xy) - self.lo
        inside = ((ij >= 0) & (ij < self.n)).all(axis=1)
        ij = (ij[inside] + self.lo) % self.n
        flat = ij[:, 0] * self.n + ij[:, 1]
        w = weight[inside]
        size = self.n * self.n
        self.weight += np.bincount(flat, w, size).reshape(self.n, self.n).astype(np.float32)
        self.total += (
            np.bincount(flat, w * score[inside], size).reshape(self.n, self.n).astype(np.float32)
        )
        return int(inside.sum())

    def known(self) -> Cells:
        """Every known cell of the window."""
        if self.lo is None:
            return _none()
        n = self.n
        return self._cells(
            np.arange(self.lo[0], self.lo[0] + n), np.arange(self.lo[1], self.lo[1] + n)
        )

    def window(self) -> np.ndarray:
        """The fused scores in window order (n x n copy, axis 0 = x, axis 1 = y; NaN
        unknown); for display and checks, not per update."""
        if self.lo is None:
            return np.full((self.n, self.n), np.nan, np.float32)
        order = np.ix_(
            (self.lo[0] + np.arange(self.n)) % self.n, (self.lo[1] + np.arange(self.n)) % self.n
        )
        w = self.weight[order]
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.where(w > 0, self.total[order] / w, np.nan).astype(np.float32)

    def value_at(self, xy: np.ndarray) -> np.ndarray:
        """Fused scores at points (N x >=2; NaN: unknown or outside the window)."""
        ij = self.cell_of(xy)
        out = np.full(len(ij), np.nan, np.float32)
        if self.lo is None:
            return out
        inside = ((ij - self.lo >= 0) & (ij - self.lo < self.n)).all(axis=1)
        s = ij[inside] % self.n
        w = self.weight[s[:, 0], s[:, 1]]
        with np.errstate(invalid="ignore", divide="ignore"):
            out[inside] = np.where(w > 0, self.total[s[:, 0], s[:, 1]] / w, np.nan)
        return out

    @property
    def origin(self) -> np.ndarray:
        """The window's corner (x, y, metres, odometry frame)."""
        return self.lo * self.cell_m


def _leaving(first: int, shift: int, n: int) -> np.ndarray:
    """World indices along one axis that leave a window of ``n`` starting at ``first`` when
    it moves by ``shift`` (|shift| < n)."""
    if shift > 0:
        return np.arange(first, first + shift)
    return np.arange(first + n + shift, first + n)


def _none() -> Cells:
    return Cells(np.zeros((0, 2), np.int64), np.zeros(0, np.float32))
