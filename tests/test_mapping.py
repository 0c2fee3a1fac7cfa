"""The rolling traversability grid: scrolling, cells, fusion, its figures against the
synthetic world's ground truth on the ground, and its entities in a recording."""

from __future__ import annotations

import shutil
import subprocess
import threading

import numpy as np
import pytest

from online_trav.frames import Calibration, Frame
from online_trav.mapping import RollingGrid, TraversabilityMap, scored_points
from online_trav.mapping.map import fused_range_m
from online_trav.online.session import Session
from online_trav.sources import open_source
from online_trav.sources.synthetic.ground_truth import SyntheticGroundTruth
from online_trav.sources.synthetic.world import Hits
from tests.test_online import tiny

R_CAM_LIDAR = np.array([[0.0, -1, 0], [0, 0, -1], [1, 0, 0]])  # x forward, z up -> camera


def _calibration() -> Calibration:
    T = np.eye(4)
    T[:3, :3] = R_CAM_LIDAR
    K = [[100.0, 0, 64], [0, 100, 24], [0, 0, 1]]
    return Calibration(K, T, (48, 128))


def test_scrolling_keeps_the_cells_that_stay_and_clears_those_that_enter():
    grid = RollingGrid(1.0, 4)
    grid.follow(np.array([0.5, 0.5]))  # window x, y in cells -2..1
    xy = np.array([[-0.5, 0.5], [0.5, 0.5], [-0.5, -1.5], [-1.5, 0.5]])
    grid.add(xy, np.array([0.2, 0.9, 0.4, 0.6], np.float32), np.ones(4, np.float32))
    left = grid.follow(np.array([1.5, 0.5]))  # one cell along x: now -1..2, x = -2 leaves
    assert [tuple(c) for c in left.ij] == [(-2, 0)] and left.value[0] == pytest.approx(0.6)
    left = grid.follow(np.array([2.5, 1.5]))  # x 0..3, y -1..2: x = -1 and y = -2 leave
    assert sorted(map(tuple, left.ij)) == [(-1, -2), (-1, 0)]
    np.testing.assert_allclose(sorted(left.value), [0.2, 0.4])
    assert grid.value_at(np.array([[0.5, 0.5]]))[0] == pytest.approx(0.9)  # it stayed
    # the storage the leaving cells held now belongs to cells that entered: unknown
    entered = np.array([[3.5, 0.5], [0.5, 2.5], [3.5, 2.5]])
    assert np.isnan(grid.value_at(entered)).all()
    assert np.isfinite(grid.window()).sum() == 1


def test_a_jump_past_the_window_hands_over_every_cell():
    grid = RollingGrid(0.5, 10)
    grid.follow(np.zeros(2))
    grid.add(np.array([[0.1, 0.1], [1.1, -1.1]]), np.ones(2, np.float32), np.ones(2, np.float32))
    left = grid.follow(np.array([100.0, 0.0]))
    assert len(left.value) == 2 and np.isnan(grid.window()).all()


def test_fusion_is_a_mean_weighted_per_point_and_unseen_cells_stay_nan():
    grid = RollingGrid(0.2, 20)
    grid.follow(np.zeros(2))
    xy = np.array([[0.05, 0.05], [0.15, 0.1], [1.01, 0.0]])
    grid.add(xy, np.array([1.0, 0.0, 0.5], np.float32), np.array([3.0, 1.0, 1.0], np.float32))
    window = grid.window()
    assert grid.value_at(xy[:1])[0] == pytest.approx(0.75)  # (3 * 1 + 1 * 0) / 4
    assert grid.value_at(xy[2:])[0] == pytest.approx(0.5)
    assert np.isfinite(window).sum() == 2  # every other cell is unknown
    assert np.isnan(grid.value_at(np.array([[0.3, 0.3], [50.0, 0.0]]))).all()
    outside = grid.add(np.array([[5.0, 0.0]]), np.ones(1, np.float32), np.ones(1, np.float32))
    assert outside == 0  # beyond the window: left out, not wrapped in


def test_a_point_takes_the_score_of_its_pixel_and_lands_in_its_cell():
    pose = np.eye(4)
    pose[:3, 3] = [100.0, 50.0, 2.0]
    yaw = np.pi / 2  # the vehicle faces +y: the point 10 m ahead lies at y + 10
    pose[:2, :2] = [[np.cos(yaw), -np.sin(yaw)], [np.sin(yaw), np.cos(yaw)]]
    scan = np.array([[10.0, 0.0, -1.0, 0.5], [-10.0, 0.0, -1.0, 0.5]], np.float32)  # one behind
    frame = Frame(0, 0.0, None, scan=scan, calibration=_calibration())
    score = np.full((48, 128), 0.1, np.float32)
    score[34, 64] = 0.9  # (x 10, z -1) in the camera: u = 64, v = 24 + 100 * 1 / 10
    points = scored_points(frame, score, pose, min_range_m=1.0)
    assert len(points.score) == 1 and points.score[0] == pytest.approx(0.9)
    np.testing.assert_allclose(points.world[0], [100.0, 60.0, 1.0], atol=1e-9)
    assert points.weight[0] == pytest.approx(1 / np.hypot(10, 1))
    config = tiny("mapping.cell_m=0.5", "mapping.extent_m=30", "mapping.max_footprint_m=null")
    grid_map = TraversabilityMap(config.mapping, config.vehicle.ground_z)
    grid_map.update(frame, score, pose)
    assert grid_map.grid.value_at(np.array([[100.2, 60.3]]))[0] == pytest.approx(0.9)
    assert np.isnan(grid_map.grid.value_at(np.array([[100.2, 59.7], [100.7, 60.3]]))).all()
    assert np.isfinite(grid_map.grid.window()).sum() == 1


def test_returns_whose_pixel_spans_more_ground_than_the_footprint_are_not_fused():
    # camera at the LiDAR, 1.73 m above the wheels' ground, fy 100: a row spans 0.5 m of
    # ground at sqrt(0.5 * 1.73 * 100) = 9.3 m
    config = tiny("mapping.max_footprint_m=0.5")
    assert fused_range_m(_calibration(), config.vehicle.ground_z, 0.5) == pytest.approx(
        np.sqrt(0.5 * 1.73 * 100)
    )
    scan = np.array([[8.0, 0.0, -1.0, 0.5], [12.0, 0.0, -1.0, 0.5]], np.float32)
    frame = Frame(0, 0.0, None, scan=scan, calibration=_calibration())
    grid_map = TraversabilityMap(config.mapping, config.vehicle.ground_z)
    points = grid_map.update(frame, np.full((48, 128), 0.7, np.float32), np.eye(4))
    np.testing.assert_allclose(points.lidar[:, 0], [8.0])  # the far one is left out
    assert np.isfinite(grid_map.grid.window()).sum() == 1


def test_a_score_map_at_another_size_is_read_at_the_same_place():
    frame = Frame(0, 0.0, None, scan=np.array([[10.0, 0, -1, 0]], np.float32),
                  calibration=_calibration())
    half = np.zeros((24, 64), np.float32)
    half[17, 32] = 0.8
    assert scored_points(frame, half, np.eye(4), 1.0).score[0] == pytest.approx(0.8)


class _Column:
    """A world of one column of surfaces (height, is ground) under every place: rays
    straight down meet the first surface below their origin."""

    size = 10.0

    def __init__(self, surfaces: list[tuple[float, bool]]) -> None:
        self.surfaces = sorted(surfaces, reverse=True)

    def ensure(self, xy) -> None:
        pass

    def cast(self, origins: np.ndarray, dirs: np.ndarray) -> Hits:
        n = len(origins)
        z = np.full(n, np.nan)
        ground = np.zeros(n, bool)
        for i, oz in enumerate(origins[:, 2]):
            z[i], ground[i] = next((h, g) for h, g in self.surfaces if h < oz)
        points = np.c_[origins[:, :2], z]
        up = np.tile([0.0, 0.0, 1.0], (n, 1))
        return Hits(origins[:, 2] - z, points, np.zeros(n, np.uint8), up,
                    np.zeros(n, np.float32), ground, np.zeros(n, np.uint16))


def _truth_over(surfaces: list[tuple[float, bool]], clearance: float) -> SyntheticGroundTruth:
    truth = object.__new__(SyntheticGroundTruth)  # the world's rule without rendering one
    truth.world, truth.traversable_hits = _Column(surfaces), lambda hits: hits.ground
    truth.T_sim_world, truth.ground_z, truth.clearance = np.eye(4), 0.0, clearance
    truth.top, truth.half_window = 20.0, 500.0
    truth._lock, truth._centre = threading.Lock(), None
    return truth


def test_on_the_map_a_canopy_higher_than_the_vehicle_does_not_block_the_ground_under_it():
    # the image masks call the ground seen under a canopy traversable: so does the map,
    # where the canopy hangs higher than vehicle.height_m
    canopy = [(6.0, False), (3.0, False), (0.0, True)]  # its top, its underside, the ground
    assert _truth_over(canopy, clearance=2.0)(np.zeros((1, 2)))[0] == 1
    assert _truth_over(canopy, clearance=3.5)(np.zeros((1, 2)))[0] == 0  # a taller vehicle
    rock = [(0.5, False), (0.0, False), (-0.1, True)]  # a closed mesh sunk into the ground
    assert _truth_over(rock, clearance=2.0)(np.zeros((1, 2)))[0] == 0
    assert _truth_over([(0.0, True)], clearance=2.0)(np.zeros((1, 2)))[0] == 1


def _grid_stream(config, frames: int, viewer=None):
    source = open_source("synthetic:unpaved", config, stop=frames)
    session = Session(
        config, None, viewer, learn=False, ground_truth=source.ground_truth_on_ground()
    )
    for frame in source:
        session.push(frame)
    return session.close()


def test_the_ground_truth_labels_through_the_grid_score_high_against_the_world():
    # the geometry alone: each frame's own image ground truth as its score
    config = tiny("mapping.fuse=ground_truth_labels", "mapping.extent_m=20")
    grid = _grid_stream(config, 8)["grid"]
    figures = grid["ground_truth"]
    assert grid["frames"] == 8 and grid["points"] > 1000
    assert figures["cells"] > 500 and 0 < figures["traversable_cells"] < figures["cells"]
    assert figures["auroc"] > 0.9, figures
    assert grid["update_ms"]["p95"] > 0


def test_a_recording_holds_the_grid_and_the_scored_points(tmp_path):
    from online_trav.viz import open_viewer

    config = tiny("mapping.fuse=ground_truth_labels", "viz.grid_every=2", "viz.max_points=2000")
    rrd = tmp_path / "x.rrd"
    _grid_stream(config, 4, open_viewer(f"save:{rrd}", config.viz))
    printed = subprocess.run(
        [shutil.which("rerun"), "rrd", "print", str(rrd)],
        capture_output=True, text=True, timeout=120,
    )
    assert printed.returncode == 0, printed.stderr
    text = printed.stdout
    assert "/world/grid" in text and "Mesh3D" in text
    assert "/world/lidar/scored" in text
