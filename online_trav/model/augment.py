"""Batch augmentations for the two views of each image, with plain torch ops.

Geometric steps (crop, flip, rotation, perspective) move the PU mask with the image, with
nearest sampling; pixels that come from outside the source become ignore (255), and ignore
stays ignore. Photometric steps (colour jitter, grayscale, blur) touch the image only.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from online_trav.config import AugmentConfig
from online_trav.frames import IGNORE

LUMA = (0.299, 0.587, 0.114)  # ITU-R 601 weights, as torchvision's rgb_to_grayscale
RGB_TO_YIQ = ((0.299, 0.587, 0.114), (0.596, -0.274, -0.322), (0.211, -0.523, 0.312))
BLUR_RADIUS_SIGMAS = 3.0  # a Gaussian kernel covers +-3 sigma


def random_crop(
    image: torch.Tensor, mask: torch.Tensor, size: int, gen: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """Square crop at a random place; an image smaller than ``size`` is padded (mask: ignore)."""
    _, h, w = image.shape
    ph, pw = max(0, size - h), max(0, size - w)
    if ph or pw:
        image = F.pad(image, (0, pw, 0, ph))
        mask = F.pad(mask, (0, pw, 0, ph), value=IGNORE)
        h, w = h + ph, w + pw
    top = int(torch.randint(0, h - size + 1, (1,), generator=gen))
    left = int(torch.randint(0, w - size + 1, (1,), generator=gen))
    rows, cols = slice(top, top + size), slice(left, left + size)
    return image[:, rows, cols], mask[rows, cols]


def random_scale(
    image: torch.Tensor, mask: torch.Tensor, scale: tuple[float, float], gen: torch.Generator
) -> tuple[torch.Tensor, torch.Tensor]:
    """Image (bilinear) and mask (nearest, codes kept) resized by a factor drawn from
    ``scale``. A fixed range of 1 draws nothing, so the default's random stream is as it
    was without this step."""
    if scale[0] == scale[1] == 1.0:
        return image, mask
    factor = float(_uniform(1, *scale, gen))
    _, h, w = image.shape
    size = (max(1, round(h * factor)), max(1, round(w * factor)))
    if size == (h, w):
        return image, mask
    image = F.interpolate(image[None], size=size, mode="bilinear", align_corners=False)[0]
    resized = F.interpolate(mask[None, None].float(), size=size, mode="nearest")[0, 0]
    return image, resized.to(mask.dtype)


def _uniform(n: int, low: float, high: float, gen: torch.Generator) -> torch.Tensor:
    return low + (high - low) * torch.rand(n, generator=gen)


def _coin(n: int, p: float, gen: torch.Generator) -> torch.Tensor:
    return torch.rand(n, generator=gen) < p


def _homography(src: torch.Tensor, dst: torch.Tensor) -> torch.Tensor:
    """B x 3 x 3 homographies mapping 4 points ``src`` (B x 4 x 2) onto ``dst``."""
    x, y = src[..., 0], src[..., 1]
    u, v = dst[..., 0], dst[..., 1]
    zero, one = torch.zeros_like(x), torch.ones_like(x)
    rows_u = torch.stack([x, y, one, zero, zero, zero, -u * x, -u * y], dim=-1)
    rows_v = torch.stack([zero, zero, zero, x, y, one, -v * x, -v * y], dim=-1)
    a = torch.cat([rows_u, rows_v], dim=1)
    b = torch.cat([u, v], dim=1)
    h = torch.linalg.solve(a, b)
    return torch.cat([h, torch.ones_like(h[:, :1])], dim=1).view(-1, 3, 3)


def random_geometry(n: int, cfg: AugmentConfig, gen: torch.Generator) -> torch.Tensor:
    """B x 3 x 3 maps from output to input coordinates (normalised, [-1, 1]): flip, then
    rotation and perspective as one homography."""
    corners = torch.tensor([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]]).expand(n, 4, 2)
    jitter = (torch.rand(n, 4, 2, generator=gen) * 2 - 1) * cfg.perspective_scale
    moved = corners + jitter * _coin(n, cfg.perspective_p, gen).view(n, 1, 1)
    angle = torch.deg2rad(_uniform(n, -cfg.rotation_deg, cfg.rotation_deg, gen))
    cos, sin = torch.cos(angle), torch.sin(angle)
    rot = torch.stack([cos, -sin, sin, cos], dim=-1).view(n, 2, 2)
    moved = moved @ rot.transpose(1, 2)
    flip = torch.where(_coin(n, cfg.flip_p, gen), -1.0, 1.0)
    moved = moved * torch.stack([flip, torch.ones(n)], dim=-1).unsqueeze(1)
    return _homography(corners, moved)


def warp(
    images: torch.Tensor, masks: torch.Tensor, maps: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """Resample images (bilinear) and masks (nearest) through output->input homographies."""
    n, _, h, w = images.shape
    ys, xs = torch.linspace(-1, 1, h), torch.linspace(-1, 1, w)
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    base = torch.stack([gx, gy, torch.ones_like(gx)], dim=-1).view(1, -1, 3)
    src = base @ maps.to(images.dtype).transpose(1, 2)
    grid = (src[..., :2] / src[..., 2:]).view(n, h, w, 2).to(images.device)
    warped = F.grid_sample(images, grid, mode="bilinear", align_corners=True)
    # shift codes by one so that zero padding marks "outside", which becomes ignore
    shifted = masks.float().unsqueeze(1) + 1.0
    sampled = F.grid_sample(shifted, grid, mode="nearest", align_corners=True)[:, 0]
    out = torch.where(sampled == 0, float(IGNORE), sampled - 1.0)
    return warped, out.to(masks.dtype)


def _gray(images: torch.Tensor) -> torch.Tensor:
    return (images * images.new_tensor(LUMA).view(1, 3, 1, 1)).sum(dim=1, keepdim=True)


def colour_jitter(images: torch.Tensor, cfg: AugmentConfig, gen: torch.Generator) -> torch.Tensor:
    """Brightness, contrast, saturation and hue (a rotation of the YIQ chroma plane)."""
    n = images.shape[0]
    on = _coin(n, cfg.jitter_p, gen).float()

    def factor(strength: float) -> torch.Tensor:
        f = _uniform(n, max(0.0, 1 - strength), 1 + strength, gen)
        return (1 + on * (f - 1)).view(n, 1, 1, 1).to(images)

    x = images * factor(cfg.brightness)
    mean = _gray(x).mean(dim=(2, 3), keepdim=True)
    x = (x - mean) * factor(cfg.contrast) + mean
    gray = _gray(x)
    x = (x - gray) * factor(cfg.saturation) + gray
    theta = 2 * math.pi * on * _uniform(n, -cfg.hue, cfg.hue, gen)
    yiq = x.new_tensor(RGB_TO_YIQ)
    cos, sin = torch.cos(theta).to(x), torch.sin(theta).to(x)
    rot = torch.zeros(n, 3, 3, dtype=x.dtype, device=x.device)
    rot[:, 0, 0] = 1
    rot[:, 1, 1], rot[:, 1, 2], rot[:, 2, 1], rot[:, 2, 2] = cos, -sin, sin, cos
    full = torch.linalg.inv(yiq) @ rot @ yiq  # n x 3 x 3, RGB -> RGB
    x = torch.einsum("nij,njhw->nihw", full, x)
    return x.clamp(0.0, 1.0)


def grayscale(images: torch.Tensor, p: float, gen: torch.Generator) -> torch.Tensor:
    on = _coin(images.shape[0], p, gen).view(-1, 1, 1, 1).to(images.device)
    return torch.where(on, _gray(images).expand_as(images), images)


def gaussian_blur(images: torch.Tensor, cfg: AugmentConfig, gen: torch.Generator) -> torch.Tensor:
    """Separable Gaussian blur with a per-image sigma; unblurred images get a delta kernel."""
    n, c, h, w = images.shape
    lo, hi = cfg.blur_sigma
    radius = max(1, math.ceil(BLUR_RADIUS_SIGMAS * hi))
    radius = min(radius, (min(h, w) - 1) // 2)
    sigma = _uniform(n, lo, hi, gen).view(n, 1)
    offsets = torch.arange(-radius, radius + 1, dtype=torch.float32).view(1, -1)
    kernel = torch.exp(-0.5 * (offsets / sigma) ** 2)
    kernel = kernel / kernel.sum(dim=1, keepdim=True)
    delta = (offsets == 0).float().expand_as(kernel)
    kernel = torch.where(_coin(n, cfg.blur_p, gen).view(n, 1), kernel, delta).to(images)
    k = kernel.repeat_interleave(c, dim=0)  # (n*c) x taps
    x = images.reshape(1, n * c, h, w)
    x = F.pad(x, (radius, radius, 0, 0), mode="reflect")
    x = F.conv2d(x, k.view(n * c, 1, 1, -1), groups=n * c)
    x = F.pad(x, (0, 0, radius, radius), mode="reflect")
    x = F.conv2d(x, k.view(n * c, 1, -1, 1), groups=n * c)
    return x.view(n, c, h, w)


def with_source_pixels(image: torch.Tensor) -> torch.Tensor:
    """The image with two more channels, the column and row of each pixel: the geometric
    steps carry them along, so each pixel of a view says where in its image it came from."""
    _, h, w = image.shape
    rows, cols = torch.meshgrid(
        torch.arange(h, dtype=image.dtype), torch.arange(w, dtype=image.dtype), indexing="ij"
    )
    return torch.cat([image, cols[None], rows[None]])


def augment_views(
    images: list[torch.Tensor],
    masks: list[torch.Tensor],
    cfg: AugmentConfig,
    gen: torch.Generator,
    source_pixels: bool = False,
) -> tuple[torch.Tensor, ...]:
    """One augmented view of each image (3 x H x W float in [0, 1]) and its mask (H x W
    uint8): returns B x 3 x S x S views and B x S x S masks, S = ``cfg.crop_size``; with
    ``source_pixels`` also B x 2 x S x S, the image column and row each pixel came from
    (what matches the cells of two views by content). The random draws are the same."""
    if source_pixels:
        images = [with_source_pixels(im) for im in images]
    pairs = [random_scale(im, m, cfg.scale, gen) for im, m in zip(images, masks, strict=True)]
    crops = [random_crop(im, m, cfg.crop_size, gen) for im, m in pairs]
    x = torch.stack([c[0] for c in crops])
    y = torch.stack([c[1] for c in crops])
    x, y = warp(x, y, random_geometry(x.shape[0], cfg, gen))
    x, where = x[:, :3], x[:, 3:]
    x = colour_jitter(x, cfg, gen)
    x = grayscale(x, cfg.grayscale_p, gen)
    x = gaussian_blur(x, cfg, gen)
    return (x, y, where) if source_pixels else (x, y)
