"""What is traversable at every place of the synthetic world, seen from above: the ground
truth of a map (``online_trav.mapping``), from the world and not from any image.

The rule is the image masks' (``source.py``): ground of a traversable material no steeper
than ``ground.max_slope_deg``; anything standing on it (a tree's trunk, a bush, a rock, a
car) makes it not traversable. A ray cast straight down from above the tallest thing goes
on through whatever it meets until it finds the ground: what hangs higher over that ground
than the vehicle stands (``vehicle.height_m``: a tree's canopy) does not block it, as the
image masks call the ground seen under a canopy traversable.

It keeps a window of tiles of its own (the source's is moved by the reader, on another
thread) over the same terrain and obstacles, which are pure functions of position.
"""

from __future__ import annotations

import threading
from dataclasses import fields

import numpy as np

from online_trav.frames import IGNORE
from online_trav.sources.synthetic import materials as mat
from online_trav.sources.synthetic.world import Hits, World

MAX_LAYERS = 8  # obstacle surfaces a ray passes through (a canopy's top and bottom, ...)
LAYER_STEP_M = 0.02  # below a surface met, where the ray goes on


class SyntheticGroundTruth:
    """``truth(xy)``: codes (1 traversable, 0 not, 255 outside the world's window) at
    points of the odometry frame's ground (the LiDAR frame at frame 0; ``ground_z`` below
    it), as ``mapping.truth.GroundTruthOnGround`` asks."""

    def __init__(self, source) -> None:
        cfg = source.cfg
        self.world = World(cfg, source.terrain, source.obstacles, source.hazards)
        self.traversable_hits = source.traversable_hits
        self.T_sim_world = np.linalg.inv(source._T_lidar0_sim)
        self.ground_z = source.vehicle.ground_z
        self.clearance = source.vehicle.height_m
        terrain = cfg.terrain
        self.top = self.world.tallest_m + 1.0
        self.half_window = terrain.window_tiles * terrain.tile_size_m / 2
        self._lock = threading.Lock()
        self._centre: np.ndarray | None = None  # of the window's middle tile

    def _window_centre(self, xy: np.ndarray) -> np.ndarray:
        """The middle of the window, moved (and the window rebuilt, tens of ms) only when
        a point lies outside it: centred on every call's points, it moved on nearly every
        frame (the cells a moving grid hands over lie on its trailing sides)."""
        outside = self._centre is None or (np.abs(xy - self._centre) >= self.half_window).any()
        if outside:
            mean = xy.mean(axis=0)
            self.world.ensure(mean)
            tile = self.world.size
            self._centre = (np.floor(mean / tile) + 0.5) * tile
        return self._centre

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        out = np.full(len(xy), IGNORE, np.uint8)
        if not len(xy):
            return out
        local = np.c_[xy, np.full(len(xy), self.ground_z)]
        sim = local @ self.T_sim_world[:3, :3].T + self.T_sim_world[:3, 3]
        with self._lock:
            centre = self._window_centre(sim[:, :2])
            inside = (np.abs(sim[:, :2] - centre) < self.half_window).all(axis=1)
            origins = np.c_[sim[inside, :2], np.full(inside.sum(), self.top)]
            hits, lowest = self._cast_to_ground(origins)
        overhead = lowest - hits.points[:, 2] > self.clearance  # inf: nothing above
        codes = (self.traversable_hits(hits) & overhead).astype(np.uint8)
        codes[~hits.hit] = IGNORE
        codes[hits.material == mat.SKY] = IGNORE
        out[inside] = codes
        return out

    def _cast_to_ground(self, origins: np.ndarray) -> tuple[Hits, np.ndarray]:
        """Rays straight down from ``origins`` through every obstacle surface to the ground
        (or the last surface, after ``MAX_LAYERS``), and the height of the lowest obstacle
        surface each passed (inf: none)."""
        down = np.broadcast_to(np.array([0.0, 0.0, -1.0]), origins.shape)
        hits = self.world.cast(origins, np.ascontiguousarray(down))
        lowest = np.full(len(origins), np.inf)
        for _ in range(MAX_LAYERS):
            through = np.flatnonzero(hits.hit & ~hits.ground)
            if not len(through):
                break
            lowest[through] = np.minimum(lowest[through], hits.points[through, 2])
            below = hits.points[through] - [0.0, 0.0, LAYER_STEP_M]
            again = self.world.cast(below, np.ascontiguousarray(down[: len(through)]))
            for name in fields(Hits):
                getattr(hits, name.name)[through] = getattr(again, name.name)
        return hits, lowest
