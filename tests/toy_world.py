"""A toy driving world for training tests: textured ground below a wavy horizon with
obstacles on it; ground truth is the ground, PU positives a strip of it in front."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from online_trav.frames import IGNORE, Frame, LabeledFrame
from online_trav.labelset import write_labelset

# a model small enough for tests on two cores (stride 8 keeps a few cells per crop)
TINY_MODEL = dict(  # every size pinned, so that the tests' models do not follow the CPU preset
    width=1.0,
    image_height=32,
    output_stride=8,
    feature_dim=8,
    pyramid_channels=8,
    flow_blocks=2,
    prototypes=8,
    contrastive_hidden=8,
    contrastive_dim=8,
    local_channels=8,
)
GROUND, OBSTACLE, SKY = (120, 95, 60), (60, 110, 50), (140, 170, 210)


def toy_frame(index: int, rng: np.random.Generator, height: int = 48, width: int = 64):
    rows, cols = np.mgrid[:height, :width]
    horizon = height * rng.uniform(0.35, 0.5) + 3 * np.sin(cols / rng.uniform(4, 9))
    ground = rows > horizon
    for _ in range(rng.integers(1, 4)):  # bushes and rocks standing on the ground
        r, c = rng.uniform(0.5, 0.9) * height, rng.uniform(0, width)
        ground &= (rows - r) ** 2 / rng.uniform(10, 40) + (cols - c) ** 2 / 30 > 1
    image = np.where(ground[..., None], GROUND, OBSTACLE).astype(np.float64)
    image[rows < horizon] = SKY
    image += rng.normal(0, 12, image.shape) * rng.uniform(0.5, 1.5)
    image = np.clip(image, 0, 255).astype(np.uint8)
    gt = ground.astype(np.uint8)
    strip = (np.abs(cols - width / 2) < width / 5) & (rows > 0.75 * height)
    pu = (strip & ground).astype(np.uint8)
    pu[:, :1] = IGNORE
    return LabeledFrame(Frame(index, index / 10.0, image, gt_mask=gt), pu, pose=np.eye(4))


def toy_labelset(root: Path, count: int, seed: int) -> Path:
    rng = np.random.default_rng(seed)
    write_labelset(root, (toy_frame(i, rng) for i in range(count)), {"source": "toy"})
    return root
