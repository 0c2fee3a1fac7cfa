"""Shared fixtures: the real sensor extracts (``ONLINE_TRAV_DATA``, default ../shared/data),
unpacked once per session, and a tiny KITTI-layout drive made per test."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import cv2
import numpy as np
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


CALIB_CAM = """calib_time: 09-Jan-2012 13:57:47
R_rect_00: 1 0 0 0 1 0 0 0 1
P_rect_02: 50 0 16 0 0 50 12 0 0 0 1 0
"""
CALIB_VELO = """R: 0 -1 0 0 0 -1 1 0 0
T: 0 0 0
"""


@pytest.fixture()
def drive(tmp_path):
    """A tiny KITTI-layout drive of 5 frames, 32x24 images and 100-point scans."""
    root = tmp_path / "2011_01_01" / "2011_01_01_drive_0001_sync"
    (root / "image_02" / "data").mkdir(parents=True)
    (root / "velodyne_points" / "data").mkdir(parents=True)
    (root.parent / "calib_cam_to_cam.txt").write_text(CALIB_CAM)  # in the date folder
    (root.parent / "calib_velo_to_cam.txt").write_text(CALIB_VELO)
    rng = np.random.default_rng(0)
    for i in range(5):
        cv2.imwrite(
            str(root / "image_02" / "data" / f"{i:010d}.png"),
            rng.integers(0, 255, (24, 32, 3), dtype=np.uint8),
        )
        rng.uniform(-5, 5, (100, 4)).astype(np.float32).tofile(
            root / "velodyne_points" / "data" / f"{i:010d}.bin"
        )
    return root


@pytest.fixture(scope="session")
def tiny_run(tmp_path_factory) -> Path:
    """A stream run of 6 frames with the tiny model of test_online (lockstep), made once:
    tests copy it or read it, never write into it."""
    from test_online import _stream, tiny

    run = tmp_path_factory.mktemp("tiny_run") / "run"
    _stream(tiny("online.lockstep=1"), run, frames=6)
    return run
