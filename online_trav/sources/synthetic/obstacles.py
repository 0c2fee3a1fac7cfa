"""Obstacles: trees, rocks, bushes, poles, fences, parked cars and walls.

Two populations. Edge obstacles stand just beside the trail, mostly on the inside of bends,
so that the wheel tracks of later frames pass behind them as seen from earlier frames (the
occlusion case the labeler must handle); fences and walls follow the trail's curve. Scattered
obstacles fill each tile away from the trail and give KISS-ICP vertical structure. Both are
drawn from generators seeded by position, so a tile looks the same whenever it is built.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from online_trav.config import SyntheticConfig, SynthObstacleConfig
from online_trav.sources.base import SourceError
from online_trav.sources.synthetic import materials as mat
from online_trav.sources.synthetic.meshes import (
    MeshBuilder,
    box,
    cylinder,
    ellipsoid,
    jitter,
    rock_mesh,
)
from online_trav.sources.synthetic.terrain import Terrain

COMPACT = ("tree", "rock", "bush", "pole")
"""Kinds that may stand anywhere; the others only stand along the trail."""
KINDS = COMPACT + ("fence", "car", "wall")


@dataclass(frozen=True)
class Proportions:
    """Fixed proportions of the primitives (their sizes are in ``synthetic.obstacles``)."""

    sink: float = 0.2
    """Share of a trunk's radius, a rock's size or a wall's thickness below the ground."""
    trunk_taper: float = 0.7
    crown_base: float = 0.35
    """The crown starts at this share of the tree height (and a round crown is this tall)."""
    bush: tuple[float, float, float] = (1.0, 1.0, 0.7)
    car_body: float = 0.55
    car_clearance_m: float = 0.25
    cabin_length: float = 0.55
    cabin_width: float = 0.9
    rails: tuple[float, ...] = (0.45, 0.85)
    """Heights of the fence rails as shares of the fence height."""


SHAPE = Proportions()


def _uniform(rng: np.random.Generator, bounds: tuple[float, ...]) -> float:
    return float(rng.uniform(bounds[0], bounds[1]))


class ObstacleField:
    """Obstacle meshes per tile for one world; ``mix_at(s)`` gives the kind weights
    (a dict kind -> weight) of the condition that owns arc length ``s``."""

    def __init__(
        self, cfg: SyntheticConfig, terrain: Terrain, seed: int, mix_at: Callable[[float], dict]
    ) -> None:
        self.cfg = cfg
        self.ocfg: SynthObstacleConfig = cfg.obstacles
        self.terrain = terrain
        self.trail = trail = terrain.trail
        self.seed = seed
        self.mix_at = mix_at
        for name, mix in ((n, p.obstacle_mix) for n, p in cfg.presets.items()):
            bad = [k for k in mix if k not in KINDS]
            if bad:
                raise SourceError(
                    f"synthetic.presets.{name}.obstacle_mix: unknown kinds {bad}; known: {KINDS}"
                )
        self._edge = self._edge_anchors()
        self._edge_xy = np.array(
            [trail.point(s)[0] + lat * trail.normal[trail.index(s)] for s, lat, _, _ in self._edge]
        ).reshape(-1, 2)

    def _edge_anchors(self) -> list[tuple[float, float, str, int]]:
        """(s, lateral, kind, rng seed) of every edge obstacle along the whole trail."""
        o = self.ocfg
        rng = np.random.default_rng([self.seed, 101])
        trail = self.trail
        hw = self.cfg.trail.half_width_m
        anchors = []
        s = float(trail.s[0])
        while s < trail.s[-1]:
            s += float(rng.exponential(o.edge_spacing_m))
            keep = rng.random() < o.edge_probability
            inside = rng.random() < o.inside_bend_probability
            gap = _uniform(rng, o.edge_gap_m)
            pick = rng.random()
            sub = int(rng.integers(1 << 31))
            if not keep or s >= trail.s[-1]:
                continue
            k = trail.index(s)
            bend = np.sign(trail.curvature[k]) or 1.0
            side = bend if inside else -bend
            kind = self._choose(self.mix_at(s), pick, KINDS)
            if kind is not None:
                anchors.append((s, side * (hw + gap), kind, sub))
        return anchors

    @staticmethod
    def _choose(mix: dict, u: float, allowed: tuple[str, ...]) -> str | None:
        kinds = [k for k in allowed if mix.get(k, 0) > 0]
        if not kinds:
            return None
        w = np.cumsum([mix[k] for k in kinds])
        return kinds[int(np.searchsorted(w, u * w[-1], side="right").clip(0, len(kinds) - 1))]

    def tile(self, tx: int, ty: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Vertices, triangles and per-triangle material of the obstacles anchored in a tile."""
        size = self.cfg.terrain.tile_size_m
        lo = np.array([tx, ty], dtype=np.float64) * size
        builder = MeshBuilder()
        inside = np.flatnonzero(np.all((self._edge_xy >= lo) & (self._edge_xy < lo + size), axis=1))
        base = self.terrain.height(self._edge_xy[inside])
        for i, z in zip(inside, base, strict=True):
            s, lateral, kind, sub = self._edge[i]
            heading = self.trail.point(s)[1]
            pos = np.append(self._edge_xy[i], z)
            self._place(builder, kind, pos, heading, lateral, s, np.random.default_rng(sub))
        rng = np.random.default_rng([self.seed, 202, tx & 0xFFFFFFFF, ty & 0xFFFFFFFF])
        count = rng.poisson(self.ocfg.scatter_per_100m2 * size * size / 100.0)
        xy = lo + rng.uniform(0, size, (count, 2))
        yaw = rng.uniform(0, 2 * np.pi, count)
        picks = rng.random(count)
        subs = rng.integers(1 << 31, size=count)
        q = self.trail.query(xy)
        kinds = [self._choose(self.mix_at(float(q.s[i])), picks[i], COMPACT) for i in range(count)]
        hw = self.cfg.trail.half_width_m
        keep = [
            i
            for i in range(count)
            if kinds[i] is not None
            and abs(q.lateral[i]) > hw + self.ocfg.clearance_m + self._footprint(kinds[i])
        ]
        base = self.terrain.height(xy[keep])
        for i, z in zip(keep, base, strict=True):
            pos = np.append(xy[i], z)
            sub = np.random.default_rng(int(subs[i]))
            self._place(builder, kinds[i], pos, yaw[i], q.lateral[i], q.s[i], sub)
        return builder.build()

    def _footprint(self, kind: str) -> float:
        o = self.ocfg
        return {
            "tree": o.trunk_radius_m[1],
            "rock": o.rock_size_m[1],
            "bush": o.bush_size_m[1],
            "pole": o.pole_radius_m,
        }[kind]

    def _place(
        self,
        b: MeshBuilder,
        kind: str,
        base: np.ndarray,
        yaw: float,
        lateral: float,
        s: float,
        rng: np.random.Generator,
    ) -> None:
        if kind in ("fence", "wall"):
            self._along_trail(b, kind == "wall", lateral, s, rng)
        elif kind == "car":
            self._car(b, base, self.trail.point(s)[1])
        else:
            getattr(self, f"_{kind}")(b, base, yaw, rng)

    def _tree(self, b: MeshBuilder, base: np.ndarray, yaw: float, rng) -> None:
        o, n = self.ocfg, self.ocfg.segments
        height = _uniform(rng, o.tree_height_m)
        trunk = _uniform(rng, o.trunk_radius_m)
        canopy = _uniform(rng, o.canopy_radius_m)
        base = base - [0, 0, SHAPE.sink * trunk]
        b.add(cylinder(trunk, SHAPE.trunk_taper * trunk, height, n), mat.ID["bark"], yaw, base)
        crown = base + [0, 0, SHAPE.crown_base * height]
        if rng.random() < o.conifer_share:
            cone = cylinder(canopy, 0.0, (1 - SHAPE.crown_base) * height, n)
            b.add(cone, mat.ID["foliage"], yaw, crown)
        else:
            v, t = ellipsoid((canopy, canopy, SHAPE.crown_base * height), n)
            b.add((jitter(v, o.jitter, rng), t), mat.ID["foliage"], yaw, crown)

    def _rock(self, b: MeshBuilder, base: np.ndarray, yaw: float, rng) -> None:
        o = self.ocfg
        size = _uniform(rng, o.rock_size_m)
        mesh = rock_mesh(size, o.segments, o.jitter, rng)
        b.add(mesh, mat.ID["stone"], yaw, base - [0, 0, SHAPE.sink * size])

    def _bush(self, b: MeshBuilder, base: np.ndarray, yaw: float, rng) -> None:
        o = self.ocfg
        size = _uniform(rng, o.bush_size_m)
        v, t = ellipsoid(tuple(size * np.array(SHAPE.bush)), o.segments)
        sunk = base - [0, 0, SHAPE.sink / 2 * size]
        b.add((jitter(v, o.jitter, rng), t), mat.ID["bush"], yaw, sunk)

    def _pole(self, b: MeshBuilder, base: np.ndarray, yaw: float, rng) -> None:
        o = self.ocfg
        height = _uniform(rng, o.pole_height_m)
        pole = cylinder(o.pole_radius_m, o.pole_radius_m, height, o.segments)
        b.add(pole, mat.ID["metal"], yaw, base)

    def _car(self, b: MeshBuilder, base: np.ndarray, heading: float) -> None:
        length, width, height = self.ocfg.car_size_m
        body = SHAPE.car_body * height
        lift = base + [0, 0, SHAPE.car_clearance_m]
        b.add(box(length, width, body), mat.ID["car"], heading, lift)
        cabin = box(SHAPE.cabin_length * length, SHAPE.cabin_width * width, height - body)
        b.add(cabin, mat.ID["car"], heading, lift + [0, 0, body])

    def _along_trail(self, b: MeshBuilder, wall: bool, lateral: float, s: float, rng) -> None:
        """A fence or wall: straight segments between points at ``lateral`` off the trail."""
        o = self.ocfg
        length = _uniform(rng, o.wall_length_m if wall else o.fence_length_m)
        height = _uniform(rng, o.wall_height_m) if wall else o.fence_height_m
        steps = max(int(np.ceil(length / o.fence_post_spacing_m)), 1)
        arc = s + np.linspace(0.0, length, steps + 1)
        k = self.trail.index(arc)
        xy = np.array([self.trail.point(a)[0] for a in arc]) + lateral * self.trail.normal[k]
        points = np.concatenate([xy, self.terrain.height(xy)[:, None]], 1)
        r = o.pole_radius_m
        for p0, p1 in zip(points[:-1], points[1:], strict=True):
            seg = p1[:2] - p0[:2]
            seg_len = float(np.hypot(*seg))
            yaw = float(np.arctan2(seg[1], seg[0]))
            mid = (p0 + p1) / 2
            if wall:
                slab = box(seg_len + o.wall_thickness_m, o.wall_thickness_m, height)
                b.add(slab, mat.ID["concrete"], yaw, mid - [0, 0, SHAPE.sink * o.wall_thickness_m])
                continue
            b.add(cylinder(r, r, height, o.segments), mat.ID["wood"], 0.0, p0)
            for frac in SHAPE.rails:
                b.add(box(seg_len, r, 2 * r), mat.ID["wood"], yaw, mid + [0, 0, frac * height])
        if not wall:
            b.add(cylinder(r, r, height, o.segments), mat.ID["wood"], 0.0, points[-1])
