"""Image preparation shared by training data and scoring, so both see the same scale."""

from __future__ import annotations

import cv2
import numpy as np
import torch


def working_size(height: int, width: int, target_height: int, multiple: int) -> tuple[int, int]:
    """(h, w) an image is resized to: ``target_height`` tall, aspect kept, both sides rounded
    to a multiple of the output stride so feature cells tile the image exactly."""
    if height <= 0 or width <= 0:
        raise ValueError(f"image size {height}x{width} is empty")
    h = max(multiple, round(target_height / multiple) * multiple)
    w = max(multiple, round(width * target_height / height / multiple) * multiple)
    return h, w


def to_working_size(
    image: np.ndarray, mask: np.ndarray, target_height: int, multiple: int
) -> tuple[np.ndarray, np.ndarray]:
    """An RGB image (area-averaged) and its label mask (nearest, codes kept) at the working
    size: how labeled frames are stored for training, online and offline alike."""
    h, w = working_size(*image.shape[:2], target_height, multiple)
    return cv2.resize(image, (w, h), interpolation=cv2.INTER_AREA), mask_at(mask, (h, w))


def mask_at(mask: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """A label or ground-truth mask at ``size`` (h, w): nearest, so its codes are kept."""
    return cv2.resize(mask, (size[1], size[0]), interpolation=cv2.INTER_NEAREST)


def resize_images(
    images: np.ndarray | list, target_height: int, multiple: int
) -> np.ndarray:
    """uint8 H x W x 3 images (one, a batch or a list of one size) area-averaged to the
    working size, as ``to_working_size`` stores labeled frames; other arrays come back as
    they are, for ``to_float_batch`` to take (and torch to resize) or reject. Resizing the
    uint8 image first, not its float copy, is most of why a KITTI frame (375 x 1242) is
    prepared in about 2 ms instead of 19."""
    if isinstance(images, list):  # np.stack refuses frames of different sizes
        images = np.stack([np.asarray(image) for image in images])
    if images.dtype != np.uint8 or images.ndim not in (3, 4) or images.shape[-1] != 3:
        return images
    h, w = working_size(*images.shape[-3:-1], target_height, multiple)
    if images.shape[-3:-1] == (h, w):
        return images
    if images.ndim == 3:
        return cv2.resize(images, (w, h), interpolation=cv2.INTER_AREA)
    return np.stack([cv2.resize(im, (w, h), interpolation=cv2.INTER_AREA) for im in images])


def image_size(images: np.ndarray | torch.Tensor | list) -> tuple[int, int]:
    """(H, W) of images as ``to_float_batch`` takes them: H x W x 3 arrays (one, a batch or
    a list) or B x 3 x H x W tensors."""
    if isinstance(images, list):
        return tuple(np.asarray(images[0]).shape[:2])
    if isinstance(images, torch.Tensor):
        return tuple(images.shape[-2:])
    return tuple(images.shape[-3:-1])


def to_float_batch(images: np.ndarray | torch.Tensor | list) -> torch.Tensor:
    """RGB images (H x W x 3 uint8, a list of them, or B x 3 x H x W uint8/float in [0, 1])
    as a B x 3 x H x W float tensor in [0, 1]."""
    if isinstance(images, list):
        images = np.stack([np.asarray(im) for im in images])
    if isinstance(images, np.ndarray):
        if images.ndim == 3:
            images = images[None]
        if images.ndim != 4 or images.shape[-1] != 3:
            raise ValueError(f"expected H x W x 3 RGB images, got shape {images.shape}")
        images = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2)
    if images.ndim != 4 or images.shape[1] != 3:
        raise ValueError(f"expected B x 3 x H x W images, got shape {tuple(images.shape)}")
    if images.dtype == torch.uint8:
        return images.float() / 255.0
    return images.float()


def normalise(images: torch.Tensor, mean: list[float], std: list[float]) -> torch.Tensor:
    """Per-channel standardisation of [0, 1] images (ImageNet statistics by default)."""
    m = images.new_tensor(mean).view(1, 3, 1, 1)
    s = images.new_tensor(std).view(1, 3, 1, 1)
    return (images - m) / s
