"""Hazards on the route: rocks, fallen logs, puddles and mud holes on the trail itself, and
the path by which the vehicle steers round each one.

Every other obstacle keeps off the trail and the vehicle drives its centreline, so the
pixels a vehicle most needs scored right never occurred and a map of where the trail
usually lies scored almost as well as a model that looks. A hazard lies on one half of
the trail, its inner edge a little off the centreline; the vehicle's path leaves the
centreline smoothly (over ``swerve_m``) towards the other half, far enough that its wheel
track passes ``clearance_m`` beside the hazard while either axle is alongside it, and
comes back. A hazard with no room for that on the other half (the track would leave the
trail) is not placed, and hazards whose swerves overlap lie on the same side, so the path
never has to cross over between them.

Rocks and logs are meshes (numbered per triangle); puddles and mud holes are ellipses of
ground whose material the world's ray casts replace (water and mud, both untraversable).
Each hazard has a number (1, 2, ...) that the source's ``gt_hazards`` image carries.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from online_trav.config import SyntheticConfig, VehicleConfig
from online_trav.sources.base import SourceError
from online_trav.sources.synthetic import materials as mat
from online_trav.sources.synthetic.meshes import MeshBuilder, cylinder, rock_mesh
from online_trav.sources.synthetic.noise import smoothstep
from online_trav.sources.synthetic.obstacles import SHAPE
from online_trav.sources.synthetic.trail import Trail

KINDS = ("rock", "log", "puddle", "mud")
POOL_MATERIAL = {"puddle": "water", "mud": "mud"}
"""Hazards that are ground, by the material they lay on the trail."""
LOG_SINK = 0.25
"""Share of a log's radius below the ground."""
AXLE_MARGIN_M = 0.5
"""The full swerve is held this much longer than the axles need it (the track turns a
little at the ends of the hold)."""
LOG_SEGMENTS = 10
FIRST_M = 5.0
"""No hazard in the route's first metres: the first frames see the trail as it was."""


@dataclass(frozen=True)
class Hazard:
    """One hazard: ``number`` in the ``gt_hazards`` images, ``s`` and ``lateral`` of its
    centre on the trail, its half extents across and along the trail, and ``offset``, the
    lateral position the vehicle's path takes to pass it."""

    number: int
    kind: str
    s: float
    lateral: float
    half_width: float
    half_length: float
    offset: float
    xy: tuple[float, float]
    yaw: float
    """Heading of the hazard's long axis (a log's, a pool's along the trail)."""
    size: tuple[float, ...]
    """A rock's radius; a log's half length and radius; a pool's half axes."""
    seed: int


class HazardField:
    """The hazards of one world and the path's lateral offset from the trail's centreline
    (``offset``, one value per trail sample; all zero without hazards)."""

    def __init__(
        self,
        world: SyntheticConfig,
        enabled: bool,
        trail: Trail,
        vehicle: VehicleConfig,
        seed: int,
    ) -> None:
        cfg = world.hazards
        self.segments, self.jitter = world.obstacles.segments, world.obstacles.jitter
        bad = [k for k in cfg.mix if k not in KINDS]
        if bad:
            raise SourceError(f"synthetic.hazards.mix: unknown kinds {bad}; known: {KINDS}")
        if enabled and cfg.per_100m > 0 and not any(w > 0 for w in cfg.mix.values()):
            raise SourceError("synthetic.hazards.mix: no kind has a positive weight")
        self.cfg = cfg
        self.trail = trail
        self.vehicle = vehicle
        self.seed = seed
        self.hazards: list[Hazard] = self._place() if enabled and cfg.per_100m > 0 else []
        self.offset = self._offsets()
        pools = [h for h in self.hazards if h.kind in POOL_MATERIAL]
        self._pools = pools
        self._pool_xy = np.array([p.xy for p in pools], dtype=np.float64).reshape(-1, 2)
        self._pool_reach = np.array([max(p.half_width, p.half_length) for p in pools])
        self._solid = [h for h in self.hazards if h.kind not in POOL_MATERIAL]
        self._solid_xy = np.array([h.xy for h in self._solid], dtype=np.float64).reshape(-1, 2)

    def _hold(self, s: float, half_length: float) -> tuple[float, float]:
        """Arc lengths of the vehicle (its LiDAR) between which the full swerve is held:
        from the front axle reaching the hazard to the rear axle leaving it."""
        v, c = self.vehicle, self.cfg.clearance_m
        start = s - half_length - c - AXLE_MARGIN_M - max(v.front_axle_x, 0.0)
        end = s + half_length + c + AXLE_MARGIN_M - min(v.rear_axle_x, 0.0)
        return start, end

    def _joins(self, start: float, end_before: float) -> bool:
        """Whether a swerve held from ``start`` overlaps, ramps included, one held until
        ``end_before``: the two hazards are passed on one side and share one plateau."""
        return start - self.cfg.swerve_m < end_before + self.cfg.swerve_m

    def _place(self) -> list[Hazard]:
        cfg, trail = self.cfg, self.trail
        hw = trail.cfg.half_width_m
        half_track = self.vehicle.track_width / 2
        rng = np.random.default_rng([self.seed, 303])
        kinds = [k for k in KINDS if cfg.mix.get(k, 0) > 0]
        weights = np.array([cfg.mix[k] for k in kinds], dtype=np.float64)
        weights /= weights.sum()
        hazards: list[Hazard] = []
        last_end, last_side = -np.inf, 0.0
        s = max(float(trail.s[0]), FIRST_M)
        end_s = float(trail.s[-1]) - cfg.swerve_m - 10.0
        while True:
            s += float(rng.exponential(100.0 / cfg.per_100m))
            kind = kinds[int(rng.choice(len(kinds), p=weights))]
            side = 1.0 if rng.random() < 0.5 else -1.0
            inner = float(rng.uniform(*cfg.inner_edge_m))
            sub = int(rng.integers(1 << 31))
            if s >= end_s:
                return hazards
            half_width, half_length, turn, size = self._extent(kind, np.random.default_rng(sub))
            start, end = self._hold(s, half_length)
            if self._joins(start, last_end):
                side = last_side  # swerves overlap: pass both on the same side
            need = half_track + cfg.clearance_m - inner  # |offset| that clears the hazard
            if need + half_track > hw - cfg.edge_margin_m:
                continue  # no room on the other half: not placed
            k = trail.index(s)
            lateral = side * (inner + half_width)
            xy = trail.xy[k] + (s - trail.s[k]) * trail.tangent[k] + lateral * trail.normal[k]
            number = len(hazards) + 1
            yaw = float(trail.heading[k] + turn)
            hazards.append(
                Hazard(number, kind, s, lateral, half_width, half_length, -side * need,
                       (float(xy[0]), float(xy[1])), yaw, size, sub)
            )
            last_end, last_side = max(last_end, end), side

    def _extent(self, kind: str, rng: np.random.Generator) -> tuple:
        """Half width across the trail, half length along it, the turn of the long axis
        from the trail's heading and the size (``Hazard.size``), drawn for one hazard."""
        cfg = self.cfg
        if kind == "rock":
            r = float(rng.uniform(*cfg.rock_radius_m))
            return r, r, float(rng.uniform(0, np.pi)), (r,)
        if kind == "log":
            half = float(rng.uniform(*cfg.log_length_m)) / 2
            radius = float(rng.uniform(*cfg.log_radius_m))
            turn = float(rng.uniform(np.radians(50), np.radians(90)) * rng.choice([-1, 1]))
            c, sn = abs(np.cos(turn)), abs(np.sin(turn))
            return half * sn + radius * c, half * c + radius * sn, turn, (half, radius)
        across = float(rng.uniform(*cfg.pool_radius_m))
        along = across * float(rng.uniform(*cfg.pool_length))
        return across, along, 0.0, (along, across)

    def _offsets(self) -> np.ndarray:
        """The path's lateral offset at each trail sample: one smooth plateau (smoothstep
        ramps of ``swerve_m``) per run of hazards whose swerves overlap, at the largest
        offset of the run. (Taking the larger of two overlapping bumps instead put a kink
        in the path where they cross: the vehicle's yaw jumped 8 degrees between two
        samples, and KISS-ICP lost 10 m in 90.)"""
        ramp = self.cfg.swerve_m
        runs: list[list[float]] = []  # [start, end, offset]
        for h in self.hazards:
            start, end = self._hold(h.s, h.half_length)
            if runs and self._joins(start, runs[-1][1]):  # same side, by _place
                run = runs[-1]
                run[1] = max(run[1], end)
                run[2] = max(run[2], h.offset, key=abs)
            else:
                runs.append([start, end, h.offset])
        s = self.trail.s
        out = np.zeros(len(s))
        for start, end, offset in runs:
            rise, fall = smoothstep(start - ramp, start, s), smoothstep(end, end + ramp, s)
            out += offset * rise * (1 - fall)
        return out

    def tile(self, lo: np.ndarray, size: float, ground_height) -> tuple[np.ndarray, ...]:
        """Vertices, triangles, per-triangle material and hazard number of the rocks and
        logs anchored in the square tile from ``lo`` (``ground_height(xy)`` places them)."""
        builder = MeshBuilder()
        numbers: list[np.ndarray] = []
        inside = np.flatnonzero(np.all((self._solid_xy >= lo) & (self._solid_xy < lo + size), 1))
        base = ground_height(self._solid_xy[inside])
        segments, jitter = self.segments, self.jitter
        for i, z in zip(inside, base, strict=True):
            h = self._solid[i]
            rng = np.random.default_rng([h.seed, 1])
            before = builder.triangles
            pos = np.array([h.xy[0], h.xy[1], z])
            if h.kind == "rock":
                mesh = rock_mesh(h.size[0], segments, jitter, rng)
                builder.add(mesh, mat.ID["stone"], h.yaw, pos - [0, 0, SHAPE.sink * h.size[0]])
            else:
                builder.add(_log(*h.size), mat.ID["bark"], h.yaw, pos)
            numbers.append(np.full(builder.triangles - before, h.number, np.uint16))
        v, t, m = builder.build()
        ids = np.concatenate(numbers) if numbers else np.zeros(0, np.uint16)
        return v, t, m, ids

    def pools_at(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Material id (``materials.SKY`` where no pool) and hazard number (0 where none)
        of the puddles and mud holes at ground points ``xy`` (N x 2)."""
        material = np.full(len(xy), mat.SKY, np.uint8)
        number = np.zeros(len(xy), np.uint16)
        if not len(self._pools) or not len(xy):
            return material, number
        lo, hi = xy.min(axis=0), xy.max(axis=0)
        near = np.all((self._pool_xy >= lo - self._pool_reach[:, None])
                      & (self._pool_xy <= hi + self._pool_reach[:, None]), axis=1)
        for i in np.flatnonzero(near):
            p = self._pools[i]
            d = xy - self._pool_xy[i]
            box = np.flatnonzero(np.all(np.abs(d) <= self._pool_reach[i], axis=1))
            c, sn = np.cos(p.yaw), np.sin(p.yaw)
            along = d[box, 0] * c + d[box, 1] * sn
            across = -d[box, 0] * sn + d[box, 1] * c
            inside = box[(along / p.half_length) ** 2 + (across / p.half_width) ** 2 <= 1.0]
            material[inside] = mat.ID[POOL_MATERIAL[p.kind]]
            number[inside] = p.number
        return material, number


def _log(half: float, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """A log lying along x, centred on the origin, resting on the ground (sunk a little)."""
    v, t = cylinder(radius, radius, 2 * half, LOG_SEGMENTS)
    return np.stack([v[:, 2] - half, v[:, 1], v[:, 0] + radius * (1 - LOG_SINK)], 1), t
