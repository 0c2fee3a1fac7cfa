"""Shared fixtures: the real sensor extracts in ../shared/data, unpacked once per session."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHARED_DATA = Path(os.environ.get("ONLINE_TRAV_DATA", REPO.parent / "shared" / "data"))


def _shared(name: str) -> Path:
    path = SHARED_DATA / name
    if not path.is_dir():
        pytest.skip(f"real data {path} is absent (set ONLINE_TRAV_DATA to the shared/data folder)")
    return path


@pytest.fixture(scope="session")
def camvid_dir() -> Path:
    return _shared("camvid_0016E5")


@pytest.fixture(scope="session")
def rellis_dir() -> Path:
    return _shared("rellis3d_00000_000104")


@pytest.fixture(scope="session")
def kitti_dir(tmp_path_factory) -> Path:
    """The shared KITTI drive with its scans unpacked into a temporary copy (read-only data)."""
    src = _shared("kitti_raw_2011_09_26_sfnd")
    drive = tmp_path_factory.mktemp("kitti") / "2011_09_26_drive_sfnd_sync"
    drive.mkdir()
    for name in ("calib_cam_to_cam.txt", "calib_velo_to_cam.txt"):
        (drive / name).symlink_to(src / name)
    (drive / "image_02").symlink_to(src / "image_02")
    subprocess.run(
        ["tar", "-xJf", str(src / "velodyne_points.tar.xz"), "-C", str(drive)], check=True
    )
    return drive
