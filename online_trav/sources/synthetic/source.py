"""``synthetic:`` source: one procedural world, a vehicle driving it, camera and LiDAR.

Frame ``i`` is at ``i / rate_hz`` s; ``gt_pose`` is ``T_world_lidar`` with world = the
LiDAR frame at frame 0, exactly what odometry estimates. Every random draw is seeded by
(seed, frame) or by position, so any frame can be read in any order and comes out the same.

Ground-truth rule (all presets): 1 = ground of a traversable material (``synthetic.
traversable``: dirt and asphalt trail, short grass; snow-covered in ``snowy``) no steeper
than ``ground.max_slope_deg``; 0 = obstacles, sky, tall grass and brush (hedges in
``paved``), water, rock fields and steep banks; 255 = a band of ``edge_ignore_px`` pixels
at every border between the two.

Presets (``synthetic.presets``; the rule above holds in each, only looks and content change):
``paved`` asphalt road, lawns, hedges, parked cars, walls and poles, clear midday sun;
``unpaved`` dirt trail through meadow, brush, ponds and rock fields with trees and fences;
``snowy`` the same world snow-covered (grass, brush and rocks white, trail packed grey),
low sun, short visibility, falling flakes and airborne LiDAR returns; ``rainy`` wet and
dark ground, overcast sky, haze, rain streaks, drops on the lens, airborne returns and
weaker LiDAR intensity; ``night`` no sun, headlights only, dark sky, image noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from online_trav.config import Config
from online_trav.frames import IGNORE as MASK_IGNORE
from online_trav.frames import Calibration, Frame
from online_trav.sources.base import FrameError, Selection, Source, SourceError
from online_trav.sources.synthetic import effects
from online_trav.sources.synthetic import materials as mat
from online_trav.sources.synthetic.camera import Camera
from online_trav.sources.synthetic.ground_truth import SyntheticGroundTruth
from online_trav.sources.synthetic.hazards import HazardField
from online_trav.sources.synthetic.lidar import Lidar, Scan
from online_trav.sources.synthetic.obstacles import ObstacleField
from online_trav.sources.synthetic.schedule import Schedule, parse_schedule
from online_trav.sources.synthetic.shading import Look, tonemap
from online_trav.sources.synthetic.surfaces import SurfacePlan
from online_trav.sources.synthetic.terrain import Terrain
from online_trav.sources.synthetic.trail import Trail
from online_trav.sources.synthetic.vehicle import Route
from online_trav.sources.synthetic.world import Hits, World


@dataclass
class Sample:
    """Everything simulated for one frame, including what a Frame does not carry
    (per-point materials for the ground-truth checks)."""

    index: int
    condition: str
    pose_sim: np.ndarray
    image: np.ndarray | None
    mask: np.ndarray | None
    scan: Scan | None
    hazards: np.ndarray | None = None
    """Hazard number of each pixel (0: none), where the world has hazards."""


class SyntheticSource(Source):
    has_lidar = True
    has_poses = True
    has_ground_truth = True

    def __init__(
        self,
        config: Config,
        schedule: Schedule,
        selection: Selection | None = None,
        hazards: bool | None = None,
    ) -> None:
        super().__init__(selection)
        cfg = config.synthetic
        mat.check(cfg)
        hz = cfg.hazards
        self.has_hazards = hz.enabled if hazards is None else hazards
        self.cfg = cfg
        self.vehicle = config.vehicle
        self.schedule = schedule
        self.rate_hz = cfg.rate_hz
        seed = schedule.seed
        self.seed = seed
        route_m = schedule.length * cfg.speed_mps / cfg.rate_hz
        trail_cfg = cfg.trail
        if self.has_hazards:  # sharper bends: the driven ground sweeps across the picture
            bends = {
                "max_heading_deg": hz.max_heading_deg,
                "bend_wavelength_m": hz.bend_wavelength_m,
            }
            trail_cfg = trail_cfg.model_copy(update=bends)
        self.trail = Trail(trail_cfg, route_m, seed)
        step_m = cfg.speed_mps / cfg.rate_hz
        self.surfaces = SurfacePlan(
            cfg.trail,
            [[mat.ID[m] for m in cfg.presets[p].surfaces] for p in schedule.presets],
            lambda s: schedule.condition_index(s / step_m),
            (float(self.trail.s[0]), float(self.trail.s[-1])),
            seed,
            hz.meadow_share if self.has_hazards else 0.0,
            hz.meadow_blend_m,
        )
        self.terrain = Terrain(cfg, self.trail, seed, self.surfaces, self.surfaces.openness)
        mixes = [cfg.presets[p].obstacle_mix for p in schedule.presets]
        self.obstacles = ObstacleField(
            cfg,
            self.terrain,
            seed,
            lambda s: mixes[int(schedule.condition_index(np.array([s / step_m]))[0])],
        )
        self.hazards = HazardField(cfg, self.has_hazards, self.trail, config.vehicle, seed)
        self.world = World(cfg, self.terrain, self.obstacles, self.hazards)
        self.route = Route(config.vehicle, self.terrain, cfg.speed_mps, self.hazards.offset)
        self.camera = Camera(cfg.camera)
        self.lidar = Lidar(cfg)
        self.looks = {p: Look(cfg, cfg.presets[p], seed) for p in schedule.presets}
        self.traversable = mat.traversable_table(cfg)
        self.max_slope_cos = float(np.cos(np.radians(cfg.ground.max_slope_deg)))
        self._T_lidar0_sim = np.linalg.inv(self.route.poses(np.zeros(1))[0])

    def raw_length(self) -> int:
        return self.schedule.length

    @property
    def calibration(self) -> Calibration:
        return self.camera.calibration

    def frame_time(self, index: int) -> float:
        return index / self.rate_hz

    def simulate(self, index: int, camera: bool = True, lidar: bool = True) -> Sample:
        """Render frame ``index`` (camera, LiDAR or both)."""
        if not 0 <= index < self.raw_length():
            raise FrameError(
                f"{self.spec or 'synthetic'}: frame {index} is outside 0..{self.raw_length() - 1}"
            )
        t = self.frame_time(index)
        pose = self.route.poses(np.array([t]))[0]
        self.world.ensure(pose[:2, 3])
        condition = self.schedule.condition(index)
        preset = self.cfg.presets[condition]
        image = mask = scan = hazards = None
        if camera:
            image, mask, hazards = self._render(index, pose, condition)
        if lidar:
            rng = np.random.default_rng([self.seed, index, 2])
            scan = self.lidar.scan(self.world, self.route.poses, t, preset, rng, self.max_slope_cos)
        return Sample(index, condition, pose, image, mask, scan, hazards)

    def material_map(self, index: int) -> np.ndarray:
        """Material id of each camera pixel of frame ``index`` (``materials.SKY``: no hit),
        without shading: what labels and ground truth are weighed by per material."""
        pose = self.route.poses(np.array([self.frame_time(index)]))[0]
        self.world.ensure(pose[:2, 3])
        origin, dirs = self.camera.rays(pose)
        return self.world.cast(origin, dirs).material.reshape(self.cfg.camera.height, -1)

    def _render(
        self, index: int, pose: np.ndarray, condition: str
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
        cfg = self.cfg
        look = self.looks[condition]
        preset = look.preset
        h, w = cfg.camera.height, cfg.camera.width
        origin, dirs = self.camera.rays(pose)
        hits = self.world.cast(origin, dirs)
        shadowed = None
        if cfg.camera.shadows and preset.sun_intensity > 0 and look.sun[2] > 0:
            far = self.world.tallest_m / look.sun[2]

            def shadowed(points: np.ndarray, normals: np.ndarray) -> np.ndarray:
                start = points + normals * cfg.camera.shadow_bias_m
                return self.world.occluded(start, np.broadcast_to(look.sun, start.shape), far)

        lamps = []
        if preset.headlights > 0:
            hl = cfg.headlights
            pitch = np.radians(hl.pitch_deg)
            axis = pose[:3, :3] @ np.array([np.cos(pitch), 0.0, -np.sin(pitch)])
            for side in (1.0, -1.0):
                lamp = np.array(hl.position_m) * [1.0, side, 1.0]
                lamps.append((pose[:3, :3] @ lamp + pose[:3, 3], axis))
        linear = look.shade(hits, dirs, shadowed, lamps, self.vehicle.track_width / 2)
        img = linear.reshape(h, w, 3).astype(np.float32)
        rng = np.random.default_rng([self.seed, index, 1])
        if preset.flakes:
            effects.flakes(img, preset, rng)
        if preset.lens_drops:
            effects.lens_drops(img, preset, index, self.seed)
        effects.sensor_noise(img, preset, rng)
        image = tonemap(img, preset.exposure, cfg.camera.gamma)

        mask = self.traversable_hits(hits).reshape(h, w).astype(np.uint8)
        if cfg.edge_ignore_px:
            k = np.ones((2 * cfg.edge_ignore_px + 1,) * 2, np.uint8)
            border = cv2.dilate(mask, k).astype(bool) & cv2.dilate(1 - mask, k).astype(bool)
            mask[border] = MASK_IGNORE
        hazards = hits.hazard.reshape(h, w) if self.has_hazards else None
        return image, mask, hazards

    def traversable_hits(self, hits: Hits) -> np.ndarray:
        """The ground-truth rule, per hit: ground of a traversable material no steeper than
        ``ground.max_slope_deg`` (the image masks' and the map's)."""
        return (
            hits.ground
            & self.traversable[hits.material]
            & (hits.normal[:, 2] >= self.max_slope_cos)
        )

    def ground_truth_on_ground(self) -> SyntheticGroundTruth:
        """The world's traversability seen from above, in the odometry frame (its own
        window of tiles: safe beside the reader's thread)."""
        return SyntheticGroundTruth(self)

    def gt_pose(self, pose_sim: np.ndarray) -> np.ndarray:
        return self._T_lidar0_sim @ pose_sim

    def read(self, index: int) -> Frame:
        return self.frame(index)

    def frame(self, index: int, camera: bool = True) -> Frame:
        """Frame ``index``; ``camera=False`` skips the image (LiDAR-only checks are faster)."""
        sample = self.simulate(index, camera=camera)
        scan = sample.scan
        return Frame(
            index=index,
            time=self.frame_time(index),
            image=sample.image,
            scan=scan.points,
            point_times=scan.times,
            calibration=self.calibration,
            gt_mask=sample.mask,
            gt_pose=self.gt_pose(sample.pose_sim),
            condition=sample.condition,
            sequence=self.spec,
            gt_hazards=sample.hazards,
        )


def open_synthetic(
    target: str, params: dict[str, str], config: Config, selection: Selection
) -> SyntheticSource:
    """Opener of the ``synthetic:`` scheme (see online_trav.sources.READERS)."""
    schedule = parse_schedule(target, params, config.synthetic)
    hazards = _switch(params["hazards"], f"synthetic:{target}") if "hazards" in params else None
    source = SyntheticSource(config, schedule, selection, hazards)
    source.spec = f"synthetic:{target}"
    return source


_ON, _OFF = ("1", "on", "true", "yes"), ("0", "off", "false", "no")


def _switch(value: str, spec: str) -> bool:
    """``?hazards=1`` or ``0`` (also on/off, true/false, yes/no)."""
    if value.lower() in _ON + _OFF:
        return value.lower() in _ON
    raise SourceError(f"{spec}: hazards={value!r} is not one of 1, 0, on, off, true, false")
