"""Image folders (e.g. CamVid) with optional class-id masks; frames carry no scans.

Layout: ``DIR/<images>/*.png|jpg`` in name order and, optionally, ``DIR/<masks>/`` with the
same file names. Sub-folder names come from the config or ``?images=..&masks=..``.
"""

from __future__ import annotations

import logging
from pathlib import Path

from online_trav.config import Config, FolderConfig
from online_trav.frames import Frame
from online_trav.sources.base import (
    FrameError,
    Selection,
    Source,
    SourceError,
    existing_dir,
    rate_param,
)
from online_trav.sources.io import describe_layout, image_layout, read_image, read_mask
from online_trav.sources.labels import traversability_mask

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg"}


class FolderSource(Source):
    def __init__(
        self,
        root: Path,
        image_dir: Path,
        mask_dir: Path | None,
        settings: FolderConfig,
        rate_hz: float,
        selection: Selection,
    ) -> None:
        super().__init__(selection)
        self.root = root
        self.settings = settings
        self.rate_hz = rate_hz
        self.images = sorted(p for p in image_dir.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.images:
            raise SourceError(f"folder:{root}: {image_dir} holds no images")
        self.mask_dir = mask_dir
        self.has_ground_truth = mask_dir is not None
        self._layout = self._first_layout()

    def _first_layout(self) -> tuple[int, int, int]:
        """(height, width, channels) of the first readable image, which every frame must
        share, as a KITTI drive's do: a corrupt one is a frame to skip."""
        for path in self.images:
            try:
                return image_layout(path)
            except FrameError as exc:
                log.warning("%s; taking the image size from a later image", exc)
        raise SourceError(f"folder:{self.root}: none of its {len(self.images)} images is readable")

    @property
    def image_size(self) -> tuple[int, int]:
        return self._layout[:2]

    def raw_length(self) -> int:
        return len(self.images)

    def read(self, index: int) -> Frame:
        path = self.images[index]
        layout = image_layout(path)
        if layout != self._layout:
            raise FrameError(
                f"{path}: image is {describe_layout(layout)}, the folder's first readable"
                f" image is {describe_layout(self._layout)}"
            )
        gt = None
        if self.mask_dir is not None:
            classes = read_mask(self.mask_dir / (path.stem + ".png"))
            gt = traversability_mask(
                classes, self.settings.traversable_classes, self.settings.ignore_classes
            )
        return Frame(
            index=index,
            time=index / self.rate_hz,
            image=read_image(path),
            gt_mask=gt,
            sequence=str(self.root),
        )


def open_folder(target: str, params: dict, config: Config, selection: Selection) -> FolderSource:
    root = existing_dir("folder", target)
    settings = config.sources.folder
    image_dir = root / params.get("images", settings.image_dir)
    if not image_dir.is_dir():
        image_dir = root
    mask_name = params.get("masks", settings.mask_dir)
    mask_dir = root / mask_name if mask_name and (root / mask_name).is_dir() else None
    rate = rate_param("folder", target, params, settings.rate_hz)
    return FolderSource(root, image_dir, mask_dir, settings, rate, selection)
