"""The live part of the world: a window of tiles around the vehicle, ray-cast with Embree.

Only ``window_tiles`` x ``window_tiles`` tiles exist at a time (memory stays bounded on any
route length); the window moves when the vehicle enters another tile. Geometry is kept
relative to the window's corner so float32 ray casting stays precise far from the start.
The window's content depends only on which tile the vehicle is in, so a frame renders the
same whatever was read before it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from online_trav._open3d import import_open3d
from online_trav.config import SyntheticConfig
from online_trav.sources.synthetic import materials as mat
from online_trav.sources.synthetic.hazards import HazardField
from online_trav.sources.synthetic.obstacles import ObstacleField
from online_trav.sources.synthetic.terrain import GroundFields, Terrain

TERRAIN_GEOMETRY = 0
OBSTACLE_GEOMETRY = 1


@dataclass
class Tile:
    vertices: np.ndarray
    triangles: np.ndarray
    fields: GroundFields
    """Material fields at the raster's cell centres (raster x raster, row = y)."""
    obstacles: tuple[np.ndarray, np.ndarray, np.ndarray]
    hazards: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
    """Rocks and logs on the trail: vertices, triangles, materials, hazard numbers."""


_FIELDS = ("lateral", "cover", "kind", "surface")
_SMOOTH = ("lateral", "cover")
"""Fields interpolated bilinearly (the others are categories, taken from the nearest cell)."""


@dataclass
class Hits:
    """Result of casting rays: distance (inf: no hit), hit point, material id (SKY: no hit),
    unit normal facing the ray, lateral offset from the trail (NaN off the ground), whether
    it hit the ground, and the number of the hazard it hit (0: none)."""

    t: np.ndarray
    points: np.ndarray
    material: np.ndarray
    normal: np.ndarray
    lateral: np.ndarray
    ground: np.ndarray
    hazard: np.ndarray

    @property
    def hit(self) -> np.ndarray:
        return np.isfinite(self.t)


def _grid_triangles(n: int) -> np.ndarray:
    """Two triangles per cell of an (n + 1) x (n + 1) vertex grid, row-major in y then x."""
    i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
    a = (i * (n + 1) + j).ravel()
    b, c, d = a + 1, a + n + 1, a + n + 2
    return np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])


class World:
    """Tiles of terrain and obstacles around the vehicle, and ray queries against them."""

    def __init__(
        self,
        cfg: SyntheticConfig,
        terrain: Terrain,
        obstacles: ObstacleField,
        hazards: HazardField,
    ) -> None:
        self.cfg = cfg
        self.terrain = terrain
        self.obstacles = obstacles
        self.hazards = hazards
        self.o3d = import_open3d()
        t = cfg.terrain
        if t.window_tiles % 2 == 0:
            raise ValueError(f"synthetic.terrain.window_tiles must be odd, got {t.window_tiles}")
        self.size = t.tile_size_m
        self.cells = int(round(self.size / t.grid_step_m))
        self.raster = int(round(self.size / t.raster_step_m))
        self._grid = _grid_triangles(self.cells)
        self._tiles: dict[tuple[int, int], Tile] = {}
        self._centre: tuple[int, int] | None = None
        self.scene = None
        self.origin = np.zeros(3)

    def _build_tile(self, tx: int, ty: int) -> Tile:
        lo = np.array([tx, ty], dtype=np.float64) * self.size
        g = np.linspace(0.0, self.size, self.cells + 1)
        gy, gx = np.meshgrid(g, g, indexing="ij")
        xy = lo + np.stack([gx.ravel(), gy.ravel()], 1)
        z = self.terrain.height(xy)
        r = (np.arange(self.raster) + 0.5) * self.cfg.terrain.raster_step_m
        ry, rx = np.meshgrid(r, r, indexing="ij")
        fields, _ = self.terrain.fields(lo + np.stack([rx.ravel(), ry.ravel()], 1))
        shape = (self.raster, self.raster)
        return Tile(
            vertices=np.concatenate([xy, z[:, None]], 1),
            triangles=self._grid,
            fields=GroundFields(*(getattr(fields, n).reshape(shape) for n in _FIELDS)),
            obstacles=self.obstacles.tile(tx, ty),
            hazards=self.hazards.tile(lo, self.size, self.terrain.height),
        )

    @property
    def tallest_m(self) -> float:
        """Nothing stands higher above a point than the hills' span plus the tallest tree."""
        t = self.cfg.terrain
        return 2 * (t.hill_m + t.bump_m) + self.cfg.obstacles.tree_height_m[1]

    def ensure(self, xy: np.ndarray) -> None:
        """Make the window cover the tile that contains ``xy`` (rebuilding if it moved)."""
        centre = (int(np.floor(xy[0] / self.size)), int(np.floor(xy[1] / self.size)))
        if centre == self._centre:
            return
        half = self.cfg.terrain.window_tiles // 2
        keys = [
            (centre[0] + i, centre[1] + j)
            for j in range(-half, half + 1)
            for i in range(-half, half + 1)
        ]
        tiles = {k: self._tiles.get(k) or self._build_tile(*k) for k in keys}
        self._tiles = tiles
        self._centre = centre
        lo = np.array(keys[0], dtype=np.float64) * self.size
        self.origin = np.array([lo[0], lo[1], 0.0])
        n = self.cfg.terrain.window_tiles
        side = n * self.raster
        self._fields = {
            name: np.zeros((side, side), np.float32 if name in _SMOOTH else np.uint8)
            for name in _FIELDS
        }
        tv, tt, ov, ot, om, on = [], [], [], [], [], []
        count = ocount = 0
        for k in keys:
            tile = tiles[k]
            i, j = k[0] - keys[0][0], k[1] - keys[0][1]
            rows = slice(j * self.raster, (j + 1) * self.raster)
            cols = slice(i * self.raster, (i + 1) * self.raster)
            for name in _FIELDS:
                self._fields[name][rows, cols] = getattr(tile.fields, name)
            tv.append(tile.vertices - self.origin)
            tt.append(tile.triangles + count)
            count += len(tile.vertices)
            v, t, m = tile.obstacles
            hv, ht, hm, hn = tile.hazards
            for verts, tris, mats, numbers in (
                (v, t, m, np.zeros(len(t), np.uint16)),
                (hv, ht, hm, hn),
            ):
                ov.append(verts - self.origin)
                ot.append(tris + ocount)
                om.append(mats)
                on.append(numbers)
                ocount += len(verts)
        self._obstacle_material = np.concatenate(om)
        self._obstacle_hazard = np.concatenate(on)
        o3c = self.o3d.core
        scene = self.o3d.t.geometry.RaycastingScene()
        scene.add_triangles(
            o3c.Tensor(np.concatenate(tv).astype(np.float32)),
            o3c.Tensor(np.concatenate(tt).astype(np.uint32)),
        )
        if ocount:
            scene.add_triangles(
                o3c.Tensor(np.concatenate(ov).astype(np.float32)),
                o3c.Tensor(np.concatenate(ot).astype(np.uint32)),
            )
        self.scene = scene

    def _rays(self, origins: np.ndarray, dirs: np.ndarray):
        o = np.broadcast_to(origins - self.origin, dirs.shape)
        return self.o3d.core.Tensor(np.concatenate([o, dirs], 1).astype(np.float32))

    def cast(self, origins: np.ndarray, dirs: np.ndarray) -> Hits:
        """Cast rays (unit ``dirs``, N x 3, world frame) from ``origins`` (3 or N x 3)."""
        ans = self.scene.cast_rays(self._rays(origins, dirs))
        t = ans["t_hit"].numpy().astype(np.float64)
        geom = ans["geometry_ids"].numpy()
        prim = ans["primitive_ids"].numpy()
        normal = ans["primitive_normals"].numpy().astype(np.float64)
        hit = np.isfinite(t)
        points = np.broadcast_to(origins, dirs.shape) + dirs * np.where(hit, t, 0.0)[:, None]
        flip = np.einsum("ij,ij->i", normal, dirs) > 0
        normal[flip] *= -1
        material = np.full(len(t), mat.SKY, dtype=np.uint8)
        lateral = np.full(len(t), np.nan, dtype=np.float32)
        hazard = np.zeros(len(t), dtype=np.uint16)
        ground = hit & (geom == TERRAIN_GEOMETRY)
        obstacle = hit & (geom == OBSTACLE_GEOMETRY)
        material[obstacle] = self._obstacle_material[prim[obstacle]]
        hazard[obstacle] = self._obstacle_hazard[prim[obstacle]]
        fields = self._lookup(points[ground, :2])
        classified = self.terrain.classify(fields)
        pool, number = self.hazards.pools_at(points[ground, :2])
        in_pool = number > 0
        classified[in_pool] = pool[in_pool]
        material[ground] = classified
        hazard[ground] = number
        lateral[ground] = fields.lateral
        return Hits(t, points, material, normal, lateral, ground, hazard)

    def _lookup(self, xy: np.ndarray) -> GroundFields:
        """Material fields at world points: smooth ones bilinear, categories nearest."""
        side = self._fields["kind"].shape[0]
        g = (xy - self.origin[:2]) / self.cfg.terrain.raster_step_m - 0.5
        i0 = np.clip(np.floor(g).astype(np.int64), 0, side - 2)
        w = np.clip(g - i0, 0.0, 1.0)
        near = np.clip(np.rint(g).astype(np.int64), 0, side - 1)
        out = {}
        for name in _FIELDS:
            f = self._fields[name]
            if name in _SMOOTH:
                c, r = i0[:, 0], i0[:, 1]
                top = f[r, c] * (1 - w[:, 0]) + f[r, c + 1] * w[:, 0]
                bottom = f[r + 1, c] * (1 - w[:, 0]) + f[r + 1, c + 1] * w[:, 0]
                out[name] = top * (1 - w[:, 1]) + bottom * w[:, 1]
            else:
                out[name] = f[near[:, 1], near[:, 0]]
        return GroundFields(**out)

    def occluded(self, origins: np.ndarray, dirs: np.ndarray, t_max: float) -> np.ndarray:
        """Whether anything lies within ``t_max`` along each ray (shadow tests)."""
        rays = self._rays(origins, dirs)
        return self.scene.test_occlusions(rays, tfar=float(t_max)).numpy().astype(bool)
