"""The synthetic world of `synthetic:` sources: terrain, trail, ground, obstacles and
sensors."""

from __future__ import annotations

from pydantic import Field

from online_trav.config.base import PositiveRange, Section
from online_trav.config.synthetic_appearance import (
    SynthMaterialConfig,
    SynthPresetConfig,
    default_materials,
    default_presets,
)


class SynthTerrainConfig(Section):
    """Heightfield built in square tiles; only a window of tiles around the vehicle exists."""

    tile_size_m: float = Field(32.0, gt=0)
    grid_step_m: float = Field(0.5, gt=0, description="heightfield vertex spacing")
    raster_step_m: float = Field(0.25, gt=0, description="resolution of the material map")
    window_tiles: int = Field(7, ge=3, description="tiles per side of the live window (odd)")
    hill_m: float = Field(3.0, ge=0, description="amplitude of the large hills")
    hill_wavelength_m: float = Field(70.0, gt=0)
    bump_m: float = Field(0.35, ge=0, description="amplitude of small undulations")
    bump_wavelength_m: float = Field(7.0, gt=0)
    octaves: int = Field(3, ge=1)


class SynthTrailConfig(Section):
    """The winding trail: a centreline of bounded heading, graded to a smooth profile."""

    half_width_m: float = Field(1.9, gt=0)
    bank_m: float = Field(2.5, gt=0, description="distance over which the grade meets terrain")
    grade_smoothing_m: float = Field(12.0, gt=0, description="std of the profile's smoothing")
    grade_follow: float = Field(
        0.8, ge=0, le=1, description="how much the trail follows the hills (1: fully)"
    )
    max_heading_deg: float = Field(55.0, gt=0, lt=90, description="largest turn off the mean")
    bend_wavelength_m: float = Field(60.0, gt=0)
    sample_step_m: float = Field(0.25, gt=0)
    behind_m: float = Field(150.0, ge=0, description="trail drawn behind the start")
    ahead_m: float = Field(200.0, ge=0, description="trail drawn beyond the last frame")
    stretch_m: PositiveRange = Field(
        (10.0, 22.0), description="length range of one stretch of one trail material"
    )
    rut_darkening: float = Field(0.3, ge=0, le=1, description="albedo loss in the wheel ruts")
    rut_width_m: float = Field(0.35, gt=0)


class SynthGroundConfig(Section):
    """Where the ground beside the trail is grass, tall grass, water or rocks."""

    shoulder_m: float = Field(3.0, ge=0, description="band beside the trail that is mostly rough")
    shoulder_bias: float = Field(0.35, ge=0, le=1, description="extra roughness in the shoulder")
    patch_wavelength_m: float = Field(9.0, gt=0)
    rough_threshold: float = Field(0.55, ge=0, le=1, description="noise above this: not grass")
    patch_edge: float = Field(0.04, gt=0, description="noise span of a patch's sloped border")
    kind_wavelength_m: float = Field(10.0, gt=0, description="size of water / rock / grass zones")
    water_share: float = Field(0.2, ge=0, le=1, description="share of rough ground that is water")
    rocks_share: float = Field(0.3, ge=0, le=1, description="share of rough ground that is rock")
    tall_grass_m: float = Field(0.6, ge=0, description="height of tall grass and brush")
    water_depth_m: float = Field(0.3, ge=0)
    rock_roughness_m: float = Field(0.3, ge=0)
    rock_wavelength_m: float = Field(1.2, gt=0)
    max_slope_deg: float = Field(22.0, gt=0, lt=90, description="steeper ground: non-traversable")


class SynthObstacleConfig(Section):
    """Obstacle placement (per tile and along the trail edge) and sizes (min, max)."""

    scatter_per_100m2: float = Field(1.6, ge=0)
    clearance_m: float = Field(0.6, ge=0, description="scattered obstacles keep off the trail")
    edge_spacing_m: float = Field(6.0, gt=0, description="mean gap of obstacles at the edge")
    edge_probability: float = Field(0.7, ge=0, le=1)
    inside_bend_probability: float = Field(0.8, ge=0, le=1)
    edge_gap_m: tuple[float, float] = Field((0.3, 1.2), description="gap to the trail's edge")
    tree_height_m: tuple[float, float] = (4.0, 11.0)
    trunk_radius_m: tuple[float, float] = (0.12, 0.35)
    canopy_radius_m: tuple[float, float] = (1.0, 2.6)
    rock_size_m: tuple[float, float] = (0.3, 1.3)
    bush_size_m: tuple[float, float] = (0.5, 1.4)
    pole_height_m: tuple[float, float] = (2.0, 5.0)
    pole_radius_m: float = Field(0.08, gt=0)
    fence_length_m: tuple[float, float] = (6.0, 16.0)
    fence_height_m: float = Field(1.1, gt=0)
    fence_post_spacing_m: float = Field(2.0, gt=0)
    car_size_m: tuple[float, float, float] = (4.3, 1.8, 1.5)
    wall_length_m: tuple[float, float] = (6.0, 18.0)
    wall_height_m: tuple[float, float] = (1.2, 3.0)
    wall_thickness_m: float = Field(0.3, gt=0)
    conifer_share: float = Field(0.5, ge=0, le=1, description="share of trees that are conifers")
    segments: int = Field(10, ge=3, description="facets around round shapes")
    jitter: float = Field(0.25, ge=0, description="relative shape noise of rocks and bushes")


class SynthHazardConfig(Section):
    """Hazards on the route, open meadows and sharper bends (``synthetic:PRESET?hazards=1``
    or ``enabled``): a world where a map of where the trail usually lies in the picture
    cannot score the pixels a vehicle most needs right."""

    enabled: bool = Field(False, description="on for every synthetic source")
    per_100m: float = Field(12.0, ge=0, description="hazards on the trail per 100 m of route")
    mix: dict[str, float] = Field(
        default_factory=lambda: {"rock": 1.0, "log": 1.0, "puddle": 1.0, "mud": 1.0},
        description="relative frequency of each hazard kind (rock, log, puddle, mud)",
    )
    rock_radius_m: PositiveRange = Field((0.3, 0.55), description="half width of a rock")
    log_length_m: PositiveRange = Field((0.9, 1.4))
    log_radius_m: PositiveRange = Field((0.12, 0.22))
    pool_radius_m: PositiveRange = Field(
        (0.35, 0.6), description="half width of a puddle or mud hole across the trail"
    )
    pool_length: PositiveRange = Field(
        (1.0, 2.5), description="a pool's length along the trail over its width"
    )
    inner_edge_m: PositiveRange = Field(
        (0.4, 0.6), description="how far the hazard's inner edge stays off the centreline"
    )
    clearance_m: float = Field(0.3, ge=0, description="gap between the wheel track and it")
    edge_margin_m: float = Field(
        0.35, ge=0, description="the wheel track keeps this inside the trail's edge, else no hazard"
    )
    swerve_m: float = Field(6.0, gt=0, description="the path leaves and rejoins over this")
    meadow_share: float = Field(
        0.15, ge=0, le=1, description="share of trail stretches that cross an open meadow"
    )
    meadow_blend_m: float = Field(6.0, gt=0, description="meadow edges fade in over this")
    max_heading_deg: float = Field(
        65.0, gt=0, lt=90, description="the trail's largest turn off the mean, in this world"
    )
    bend_wavelength_m: float = Field(40.0, gt=0, description="the trail's bends, in this world")


class SynthCameraConfig(Section):
    height: int = Field(192, gt=0)
    width: int = Field(512, gt=0)
    hfov_deg: float = Field(90.0, gt=0, lt=170)
    position_m: tuple[float, float, float] = Field(
        (0.3, 0.0, -0.15), description="camera centre in the LiDAR frame (x fwd, y left, z up)"
    )
    pitch_deg: float = Field(6.0, description="downward tilt of the optical axis")
    shadows: bool = Field(True, description="cast shadow rays toward the sun")
    shadow_bias_m: float = Field(0.02, gt=0, description="shadow rays start this far off")
    gamma: float = Field(1.8, gt=0)


class SynthLidarConfig(Section):
    beams: int = Field(32, gt=0)
    azimuth_steps: int = Field(1024, gt=0)
    fov_up_deg: float = Field(10.0)
    fov_down_deg: float = Field(-30.0)
    max_range_m: float = Field(100.0, gt=0)
    min_range_m: float = Field(0.5, ge=0)
    range_noise_m: float = Field(0.02, ge=0)
    intensity_noise: float = Field(0.03, ge=0)
    sweep_s: float = Field(0.1, gt=0, description="one revolution; points carry times in it")
    water_dropout: float = Field(0.9, ge=0, le=1, description="beams lost on water (specular)")
    airborne_range_m: tuple[float, float] = (1.0, 10.0)
    airborne_intensity: float = Field(0.05, ge=0, le=1)


class SynthHeadlightConfig(Section):
    position_m: tuple[float, float, float] = Field(
        (1.9, 0.7, -1.0), description="left lamp in the LiDAR frame; the right one is mirrored"
    )
    pitch_deg: float = Field(3.0, description="downward aim")
    cone_deg: float = Field(45.0, gt=0, lt=90, description="half angle of the beam")


class SyntheticConfig(Section):
    """The procedural world of `synthetic:` sources (presets, world, sensors)."""

    seed: int = Field(0, description="world seed when the spec gives none")
    frames: int = Field(2000, gt=0, description="frames per condition when the spec has no @N")
    rate_hz: float = Field(10.0, gt=0)
    speed_mps: float = Field(3.0, gt=0)
    traversable: list[str] = Field(
        ["dirt", "asphalt", "grass"], description="ground materials that are traversable"
    )
    edge_ignore_px: int = Field(1, ge=0, description="mask band at class borders set to 255")
    materials: dict[str, SynthMaterialConfig] = Field(default_factory=default_materials)
    presets: dict[str, SynthPresetConfig] = Field(default_factory=default_presets)
    terrain: SynthTerrainConfig = SynthTerrainConfig()
    trail: SynthTrailConfig = SynthTrailConfig()
    ground: SynthGroundConfig = SynthGroundConfig()
    obstacles: SynthObstacleConfig = SynthObstacleConfig()
    hazards: SynthHazardConfig = SynthHazardConfig()
    camera: SynthCameraConfig = SynthCameraConfig()
    lidar: SynthLidarConfig = SynthLidarConfig()
    headlights: SynthHeadlightConfig = SynthHeadlightConfig()
