"""Readers and odometry on the shared real-data extracts (KITTI raw, RELLIS-3D, CamVid)."""

from __future__ import annotations

import math

import cv2
import numpy as np
import pytest

from online_trav.config import Config
from online_trav.odometry import Odometry
from online_trav.sources import open_source
from online_trav.sources.kitti import read_calib_file

KITTI_LIDAR_HEIGHT_M = 1.73  # Velodyne above the road in the KITTI set-up


@pytest.fixture(scope="module")
def kitti_frames(kitti_dir):
    return list(open_source(f"kitti:{kitti_dir}"))


def test_kitti_drive_has_78_frames_of_full_scans(kitti_frames):
    assert len(kitti_frames) == 78
    assert all(f.image.shape == (375, 1242, 3) and f.image.dtype == np.uint8 for f in kitti_frames)
    sizes = np.array([len(f.scan) for f in kitti_frames])
    assert 100_000 < np.median(sizes) < 130_000
    assert all(f.scan.dtype == np.float32 and f.scan.shape[1] == 4 for f in kitti_frames)
    np.testing.assert_allclose(np.diff([f.time for f in kitti_frames]), 0.1)


def test_kitti_ground_points_project_into_the_lower_image(kitti_frames):
    frame = kitti_frames[0]
    uv, depth, idx = frame.calibration.project(frame.scan)
    ground = frame.scan[idx, 2] < -(KITTI_LIDAR_HEIGHT_M - 0.2)
    assert ground.sum() > 1000
    rows = uv[ground, 1] / frame.calibration.height
    assert np.mean(rows > 0.55) > 0.95  # the road is below the horizon (row ~0.46 here)
    assert np.median(uv[~ground, 1]) < np.median(uv[ground, 1])


def test_kitti_projection_matches_the_official_formula(kitti_dir, kitti_frames):
    """x_img = P_rect_02 R_rect_00 [R|T]_velo_to_cam x_velo, baseline of image_02 included."""
    calib = kitti_frames[0].calibration
    cam = read_calib_file(kitti_dir / "calib_cam_to_cam.txt")
    velo = read_calib_file(kitti_dir / "calib_velo_to_cam.txt")
    R_rect = np.eye(4)
    R_rect[:3, :3] = cam["R_rect_00"].reshape(3, 3)
    T_velo = np.eye(4)
    T_velo[:3, :3], T_velo[:3, 3] = velo["R"].reshape(3, 3), velo["T"]
    pts = kitti_frames[0].scan[kitti_frames[0].scan[:, 0] > 5][:500]
    homog = np.c_[pts[:, :3], np.ones(len(pts))]
    official = (cam["P_rect_02"].reshape(3, 4) @ R_rect @ T_velo @ homog.T).T
    official = official[:, :2] / official[:, 2:]
    ours = (calib.K @ calib.to_camera(pts).T).T
    np.testing.assert_allclose(ours[:, :2] / ours[:, 2:], official, atol=1e-6)
    assert 0.05 < calib.T_cam_lidar[0, 3] - (R_rect @ T_velo)[0, 3] < 0.07  # 6 cm baseline


def test_kitti_odometry_moves_forward_5_to_10_m(kitti_frames):
    odometry = Odometry(Config().odometry)
    poses = [odometry.update(f) for f in kitti_frames]
    final = poses[-1]
    assert 5.0 <= final[0, 3] <= 10.0, final[:3, 3]
    assert abs(final[1, 3]) < 1.0
    heading = math.degrees(math.atan2(final[1, 0], final[0, 0]))
    assert abs(heading) < 10.0
    assert odometry.jumps == 0


def test_rellis_point_labels_agree_with_the_image_mask(rellis_dir):
    source = open_source(f"rellis:{rellis_dir}")
    frame = next(iter(source))
    raw = np.fromfile(rellis_dir / "000104.bin", dtype=np.float32).reshape(-1, 4)
    labels = np.fromfile(rellis_dir / "000104.label", dtype=np.uint32) & 0xFFFF
    returned = np.any(raw[:, :3] != 0, axis=1)
    np.testing.assert_array_equal(frame.scan, raw[returned])
    labels = labels[returned]
    mask = cv2.imread(str(next(rellis_dir.glob("frame*.png"))), cv2.IMREAD_UNCHANGED)
    uv, _, idx = frame.calibration.project(frame.scan)
    pixel_class = mask[uv[:, 1].astype(int), uv[:, 0].astype(int)]
    point_class = labels[idx]
    assert len(idx) > 5000
    for cls in (3, 19, 4):  # grass, bush, tree
        on_same = np.mean(pixel_class[point_class == cls] == cls)
        chance = np.mean(mask == cls)
        assert on_same > 2.5 * chance, (cls, on_same, chance)
    assert np.mean(pixel_class == point_class) > 0.7
    gt = frame.gt_mask
    assert set(np.unique(gt)) <= {0, 1, 255} and (gt == 1).any() and (gt == 0).any()


def test_camvid_folder_maps_road_to_traversable(camvid_dir):
    source = open_source(f"folder:{camvid_dir}", start=70)
    assert len(source) == 31 and not source.has_lidar
    frame = next(iter(source))
    assert frame.index == 70 and frame.scan is None
    assert frame.image.shape == (360, 480, 3)
    assert set(np.unique(frame.gt_mask)) <= {0, 1, 255}
    assert 0.1 < np.mean(frame.gt_mask == 1) < 0.6
