"""How the synthetic world looks: its materials and the conditions (presets) that light
and recolour them."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from online_trav.config.base import Section


class SynthMaterialConfig(Section):
    """Look and LiDAR response of one material (colour is linear RGB in [0, 1])."""

    color: tuple[float, float, float]
    texture_contrast: float = Field(0.3, ge=0, description="albedo variation of the noise")
    texture_scale_m: float = Field(0.6, gt=0, description="wavelength of the texture noise")
    reflectivity: float = Field(0.3, ge=0, le=1, description="LiDAR intensity at normal incidence")
    specular: float = Field(0.0, ge=0, le=1, description="share of sky colour it reflects")


def default_materials() -> dict[str, SynthMaterialConfig]:
    """The built-in materials, made afresh for each config that takes the default."""
    m = SynthMaterialConfig
    return {
        "dirt": m(color=(0.42, 0.32, 0.22), texture_contrast=0.35, reflectivity=0.25),
        "asphalt": m(color=(0.2, 0.2, 0.21), texture_contrast=0.15, reflectivity=0.12),
        "grass": m(color=(0.28, 0.42, 0.15), texture_contrast=0.3, reflectivity=0.45),
        "tall_grass": m(
            color=(0.5, 0.48, 0.22), texture_contrast=0.6, texture_scale_m=0.25, reflectivity=0.4
        ),
        "water": m(
            color=(0.06, 0.09, 0.1),
            texture_contrast=0.1,
            texture_scale_m=2.0,
            reflectivity=0.02,
            specular=0.5,
        ),
        "rocks": m(
            color=(0.3, 0.29, 0.27), texture_contrast=0.6, texture_scale_m=0.3, reflectivity=0.35
        ),
        "mud": m(
            color=(0.2, 0.14, 0.09),
            texture_contrast=0.25,
            texture_scale_m=0.4,
            reflectivity=0.15,
            specular=0.15,
        ),
        "bark": m(
            color=(0.25, 0.17, 0.11), texture_contrast=0.4, texture_scale_m=0.2, reflectivity=0.3
        ),
        "foliage": m(
            color=(0.12, 0.28, 0.09), texture_contrast=0.6, texture_scale_m=0.4, reflectivity=0.5
        ),
        "stone": m(
            color=(0.5, 0.48, 0.45), texture_contrast=0.35, texture_scale_m=0.3, reflectivity=0.35
        ),
        "bush": m(
            color=(0.18, 0.33, 0.1), texture_contrast=0.55, texture_scale_m=0.3, reflectivity=0.45
        ),
        "metal": m(color=(0.55, 0.55, 0.57), texture_contrast=0.1, reflectivity=0.7),
        "wood": m(
            color=(0.45, 0.32, 0.2), texture_contrast=0.3, texture_scale_m=0.15, reflectivity=0.3
        ),
        "car": m(color=(0.55, 0.08, 0.07), texture_contrast=0.05, reflectivity=0.8, specular=0.2),
        "concrete": m(color=(0.62, 0.6, 0.56), texture_contrast=0.2, reflectivity=0.4),
    }


class SynthPresetConfig(Section):
    """One condition of the synthetic world: what the ground is made of and how it looks."""

    surfaces: list[Literal["dirt", "asphalt", "grass"]] = Field(
        ["dirt", "grass"],
        min_length=1,
        description="trail materials, taken in turn stretch by stretch (grass: a two-track)",
    )
    obstacle_mix: dict[str, float] = Field(
        default_factory=lambda: {"tree": 4, "rock": 3, "bush": 3, "pole": 1, "fence": 1},
        description="relative frequency of each obstacle kind",
    )
    palette: dict[str, tuple[float, float, float]] = Field(
        default_factory=dict, description="material colours that differ from synthetic.materials"
    )
    sun_elevation_deg: float = Field(40.0, ge=-90, le=90)
    sun_azimuth_deg: float = Field(30.0, description="direction the sunlight comes from")
    sun_intensity: float = Field(1.0, ge=0)
    ambient: float = Field(0.35, ge=0, description="sky light on a surface facing up")
    sky_zenith: tuple[float, float, float] = (0.25, 0.45, 0.85)
    sky_horizon: tuple[float, float, float] = (0.7, 0.8, 0.92)
    haze: tuple[float, float, float] = Field((0.7, 0.78, 0.88), description="colour of far haze")
    visibility_m: float = Field(250.0, gt=0, description="distance where haze reaches 63%")
    exposure: float = Field(1.0, gt=0, description="gain before tone mapping")
    wetness: float = Field(0.0, ge=0, le=1, description="darkens albedo, adds sky reflection")
    headlights: float = Field(0.0, ge=0, description="headlight strength (0: off)")
    sensor_noise: float = Field(0.0, ge=0, description="std of image noise in [0, 1] units")
    lens_drops: int = Field(0, ge=0, description="water drops on the lens")
    flakes: int = Field(0, ge=0, description="falling flakes or streaks drawn in the image")
    flake_color: tuple[float, float, float] = (0.95, 0.95, 0.97)
    flake_size_px: int = Field(1, ge=1, description="radius of a flake (thickness of a streak)")
    flake_length_px: int = Field(0, ge=0, description="streak length (0: round flakes)")
    flake_slant: float = Field(0.2, description="sideways run of a streak per pixel of length")
    flake_opacity: tuple[float, float] = (0.3, 1.0)
    lens_drop_blur_px: float = Field(2.0, gt=0, description="blur of the view through a drop")
    lens_drop_radius_px: tuple[float, float] = (6.0, 16.0)
    lens_drop_life_frames: int = Field(40, gt=0, description="frames a lens drop stays")
    lens_drop_refraction: float = Field(
        0.6, ge=0, description="how far a drop inverts the view behind it"
    )
    airborne_fraction: float = Field(
        0.0, ge=0, le=0.1, description="LiDAR beams returned by snow or rain in the air"
    )
    lidar_dropout: float = Field(0.0, ge=0, lt=1, description="beams lost at random")
    intensity_scale: float = Field(1.0, ge=0, description="LiDAR intensity factor (wet: lower)")


def default_presets() -> dict[str, SynthPresetConfig]:
    """The built-in conditions, made afresh for each config that takes the default."""
    p = SynthPresetConfig
    return {
        "paved": p(
            surfaces=["asphalt", "grass"],
            obstacle_mix={"tree": 2, "pole": 2, "car": 3, "wall": 2, "bush": 2, "fence": 1},
            palette={"grass": (0.2, 0.45, 0.12), "tall_grass": (0.18, 0.3, 0.1)},
            sun_elevation_deg=55.0,
            sky_zenith=(0.15, 0.35, 0.9),
            sky_horizon=(0.6, 0.75, 0.95),
            visibility_m=400.0,
            exposure=1.05,
        ),
        "unpaved": p(),
        "snowy": p(
            palette={
                "dirt": (0.55, 0.52, 0.5),
                "grass": (0.88, 0.9, 0.93),
                "tall_grass": (0.72, 0.74, 0.76),
                "rocks": (0.6, 0.6, 0.62),
                "foliage": (0.35, 0.42, 0.38),
                "bush": (0.7, 0.74, 0.74),
                "water": (0.3, 0.36, 0.42),
            },
            sun_elevation_deg=20.0,
            sun_intensity=0.6,
            ambient=0.55,
            sky_zenith=(0.62, 0.66, 0.72),
            sky_horizon=(0.85, 0.86, 0.88),
            haze=(0.85, 0.86, 0.88),
            visibility_m=90.0,
            exposure=1.0,
            flakes=250,
            airborne_fraction=0.02,
            lidar_dropout=0.02,
        ),
        "rainy": p(
            palette={"dirt": (0.3, 0.22, 0.15), "grass": (0.2, 0.3, 0.12)},
            sun_elevation_deg=50.0,
            sun_intensity=0.15,
            ambient=0.45,
            sky_zenith=(0.36, 0.38, 0.42),
            sky_horizon=(0.5, 0.52, 0.55),
            haze=(0.45, 0.47, 0.5),
            visibility_m=120.0,
            exposure=0.9,
            wetness=0.35,
            lens_drops=14,
            flakes=120,
            flake_color=(0.7, 0.72, 0.76),
            flake_length_px=9,
            airborne_fraction=0.01,
            lidar_dropout=0.05,
            intensity_scale=0.7,
        ),
        "night": p(
            sun_elevation_deg=30.0,
            sun_intensity=0.0,
            ambient=0.02,
            sky_zenith=(0.005, 0.007, 0.02),
            sky_horizon=(0.02, 0.025, 0.04),
            haze=(0.01, 0.012, 0.02),
            visibility_m=150.0,
            exposure=1.4,
            headlights=20.0,
            sensor_noise=0.025,
        ),
    }
