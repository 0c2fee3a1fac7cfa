"""Image effects of the weather and the sensor: falling flakes or rain streaks, water
drops on the lens, and sensor noise. All draws come from the frame's own generator."""

from __future__ import annotations

import cv2
import numpy as np

from online_trav.config import SynthPresetConfig


def flakes(img: np.ndarray, preset: SynthPresetConfig, rng: np.random.Generator) -> None:
    """Draw ``preset.flakes`` flakes (dots) or streaks (lines) into a linear float image."""
    h, w = img.shape[:2]
    xs = rng.uniform(0, w, preset.flakes)
    ys = rng.uniform(0, h, preset.flakes)
    alpha = rng.uniform(*preset.flake_opacity, preset.flakes)
    layer = np.zeros((h, w), dtype=np.float32)
    for x, y, a in zip(xs, ys, alpha, strict=True):
        if preset.flake_length_px:
            run = preset.flake_slant * preset.flake_length_px
            end = (int(x + run), int(y + preset.flake_length_px))
            cv2.line(layer, (int(x), int(y)), end, float(a), preset.flake_size_px)
        else:
            cv2.circle(layer, (int(x), int(y)), preset.flake_size_px, float(a), -1)
    a = layer[..., None]
    img *= 1 - a
    img += a * np.array(preset.flake_color)


def lens_drops(img: np.ndarray, preset: SynthPresetConfig, index: int, seed: int) -> None:
    """Water drops that stay on the lens for a while: each shows a blurred, inverted view."""
    h, w = img.shape[:2]
    blurred = cv2.GaussianBlur(img, (0, 0), preset.lens_drop_blur_px)
    life = preset.lens_drop_life_frames
    for j in range(preset.lens_drops):
        phase = (j * life) // max(preset.lens_drops, 1)
        epoch = (index + phase) // life
        rng = np.random.default_rng([seed, 303, j, epoch])
        cx, cy = rng.uniform(0, w), rng.uniform(0, h)
        r = rng.uniform(*preset.lens_drop_radius_px)
        x0, x1 = int(max(cx - r, 0)), int(min(cx + r + 1, w))
        y0, y1 = int(max(cy - r, 0)), int(min(cy + r + 1, h))
        if x0 >= x1 or y0 >= y1:
            continue
        yy, xx = np.mgrid[y0:y1, x0:x1].astype(np.float32)
        dx, dy = xx - cx, yy - cy
        inside = dx * dx + dy * dy <= r * r
        k = preset.lens_drop_refraction
        sx = np.clip(cx - k * dx, 0, w - 1).astype(np.int64)
        sy = np.clip(cy - k * dy, 0, h - 1).astype(np.int64)
        patch = img[y0:y1, x0:x1]
        patch[inside] = blurred[sy[inside], sx[inside]]


def sensor_noise(img: np.ndarray, preset: SynthPresetConfig, rng: np.random.Generator) -> None:
    if preset.sensor_noise > 0:
        img += rng.normal(0.0, preset.sensor_noise, img.shape).astype(img.dtype)
