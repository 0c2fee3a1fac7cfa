"""The synthetic world (issue 3): spec, determinism, ground truth, odometry, presets, KITTI.

Sources are cached per (preset, config) because building the tile window costs seconds.
The 200-frame odometry checks use a reduced LiDAR (512 azimuth steps instead of 1024) and a
5-tile window so that they run in seconds on two shared cores; the full-resolution figures
are in the issue note.
"""

from __future__ import annotations

import functools
import itertools
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from sklearn.metrics import roc_auc_score

from online_trav.config import Config
from online_trav.odometry import Drift, Odometry
from online_trav.sources import SourceError, open_source
from online_trav.sources.synthetic import materials as mat

REPO = Path(__file__).resolve().parents[1]
PRESETS = ("paved", "unpaved", "snowy", "rainy", "night")
ROW_PRIOR_MAX = 0.85
GT_CONSISTENCY_MIN = 0.98
DRIFT_MAX = 0.02
MATERIAL_SHARE_MIN = 0.2
"""Each trail material of a preset lies under the vehicle this much of the first 300 frames."""
STAT_MARGIN = 10.0
"""Smallest distance (0-255 units) between any two presets' (mean R, G, B, brightness,
contrast) vectors."""
SAMPLE_FRAMES = range(0, 300, 60)


def small_config() -> Config:
    cfg = Config()
    cfg.synthetic.camera.height = 48
    cfg.synthetic.camera.width = 128
    cfg.synthetic.lidar.azimuth_steps = 256
    cfg.synthetic.terrain.window_tiles = 3
    return cfg


def drift_config() -> Config:
    cfg = Config()
    cfg.synthetic.lidar.azimuth_steps = 512
    cfg.synthetic.terrain.window_tiles = 5
    return cfg


@functools.cache
def source(spec: str, kind: str = "default"):
    cfg = {"default": Config, "small": small_config, "drift": drift_config}[kind]()
    return open_source(spec, cfg)


@functools.cache
def samples(preset: str) -> list:
    src = source(f"synthetic:{preset}@300")
    return [src.simulate(i) for i in SAMPLE_FRAMES]


def test_default_source_is_synthetic_unpaved():
    src = source("synthetic:unpaved", "small")
    assert open_source(None, small_config()).spec == "synthetic:unpaved"
    assert len(src) == Config().synthetic.frames
    assert src.has_lidar and src.has_poses and src.has_ground_truth


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("synthetic:muddy", "unknown preset muddy"),
        ("synthetic:unpaved@x", "@x is not a frame count"),
        ("synthetic:unpaved@0", "positive frame count"),
        ("synthetic:unpaved?seed=abc", "seed='abc' is not an integer"),
        ("synthetic:unpaved?speed=3", "unknown key .speed.; known: seed"),
    ],
)
def test_bad_specs_name_the_input(spec, message):
    with pytest.raises(SourceError, match=message):
        open_source(spec, small_config())


def test_bad_config_names_the_key():
    cfg = small_config()
    cfg.synthetic.presets["unpaved"].obstacle_mix = {"tree": 1, "dragon": 2}
    with pytest.raises(SourceError, match="unpaved.obstacle_mix: unknown kinds"):
        open_source("synthetic:unpaved", cfg)
    cfg = small_config()
    cfg.synthetic.traversable = ["dirt", "bark"]
    with pytest.raises(SourceError, match="synthetic.traversable"):
        open_source("synthetic:unpaved", cfg)


def test_frame_fields():
    src = source("synthetic:unpaved@20", "small")
    f = src.read(3)
    cal = src.calibration
    assert f.image.shape == (*cal.image_size, 3) and f.image.dtype == np.uint8
    assert f.gt_mask.shape == cal.image_size
    assert set(np.unique(f.gt_mask)) <= {0, 1, 255}
    assert f.scan.dtype == np.float32 and f.scan.shape[1] == 4
    assert len(f.point_times) == len(f.scan)
    sweep = src.cfg.lidar.sweep_s
    assert f.point_times.min() >= 0 and f.point_times.max() < sweep
    assert f.condition == "unpaved" and f.sequence == "synthetic:unpaved@20"
    assert f.time == pytest.approx(0.3)
    np.testing.assert_allclose(src.read(0).gt_pose, np.eye(4), atol=1e-12)
    step = np.linalg.norm(f.gt_pose[:3, 3] - src.read(2).gt_pose[:3, 3])
    assert step == pytest.approx(Config().synthetic.speed_mps / src.rate_hz, rel=0.05)


def test_calibration_is_the_one_rendered_with():
    """Camera-ray hit points project back into the pixel they were cast through."""
    src = source("synthetic:unpaved@20", "small")
    sample = src.simulate(5, lidar=False)
    origin, dirs = src.camera.rays(sample.pose_sim)
    hits = src.world.cast(origin, dirs)
    pix = np.flatnonzero(hits.hit)
    pts_lidar = (np.linalg.inv(sample.pose_sim) @ np.c_[hits.points[pix], np.ones(len(pix))].T).T
    uv, _, idx = src.calibration.project(pts_lidar)
    w = src.calibration.width
    expect = np.stack([pix[idx] % w, pix[idx] // w], 1)
    assert len(idx) > 0.95 * len(pix)
    assert np.mean(np.all(np.floor(uv).astype(int) == expect, axis=1)) > 0.99


def test_wheels_rest_on_the_ground():
    """The labeler's wheel contact points (config.vehicle) lie on the rendered terrain."""
    src = source("synthetic:unpaved@400", "small")
    v = Config().vehicle
    wheels = np.array(
        [
            [x, y, v.ground_z, 1.0]
            for x in (v.front_axle_x, v.rear_axle_x)
            for y in (v.track_width / 2, -v.track_width / 2)
        ]
    )
    for t in (0.0, 7.3, 21.0, 33.3):
        pose = src.route.poses(np.array([t]))[0]
        contact = (pose @ wheels.T).T
        ground = src.terrain.height(contact[:, :2])
        assert np.abs(contact[:, 2] - ground).max() < 0.05


def test_terrain_is_uneven_along_the_route():
    src = source("synthetic:unpaved@400", "small")
    poses = src.route.poses(np.arange(0, 40, 0.5))
    assert np.ptp(poses[:, 2, 3]) > 0.2  # the vehicle climbs and descends
    xy = poses[::10, :2, 3][:, None, :] + np.random.default_rng(0).uniform(-30, 30, (1, 200, 2))
    local = src.terrain.height(xy.reshape(-1, 2)).reshape(len(xy), -1)
    assert np.all(np.ptp(local, axis=1) > 0.2)


def test_obstacles_stand_at_the_edge_mostly_inside_bends():
    src = source("synthetic:unpaved@400", "small")
    hw = src.cfg.trail.half_width_m
    trail = src.trail
    anchors = [(s, lat) for s, lat, _, _ in src.obstacles._edge if 0 <= s <= 120]
    assert len(anchors) >= 10
    gaps = np.abs([lat for _, lat in anchors]) - hw
    assert gaps.min() >= src.cfg.obstacles.edge_gap_m[0] - 1e-9 and gaps.max() <= 1.5
    bends = [(lat, trail.curvature[trail.index(s)]) for s, lat in anchors]
    inside = [np.sign(lat) == np.sign(k) for lat, k in bends if abs(k) > 0.01]
    assert np.mean(inside) >= 0.6


def test_same_seed_same_frames_different_seed_different_world():
    a = source("synthetic:unpaved@30?seed=7", "small")
    b = open_source("synthetic:unpaved@30?seed=7", small_config())
    c = source("synthetic:unpaved@30?seed=8", "small")
    for i in (12, 3):  # out of order on purpose: frames do not depend on reading order
        fa, fb, fc = a.read(i), b.read(i), c.read(i)
        assert np.array_equal(fa.image, fb.image) and np.array_equal(fa.gt_mask, fb.gt_mask)
        assert np.array_equal(fa.scan, fb.scan) and np.array_equal(fa.gt_pose, fb.gt_pose)
        assert not np.array_equal(fa.image, fc.image)
        assert not np.allclose(fa.gt_pose, fc.gt_pose) or i == 0
    assert not np.allclose(a.trail.xy[-1], c.trail.xy[-1])


@pytest.mark.parametrize("preset", PRESETS)
@pytest.mark.parametrize("seed", [0, 1])
def test_the_route_drives_on_every_trail_material_of_its_preset(preset, seed):
    src = source(f"synthetic:{preset}@300?seed={seed}", "small")
    times = np.arange(300) / src.rate_hz
    xy = src.route.poses(times)[:, :2, 3]
    under = src.terrain.classify(src.terrain.fields(xy)[0])  # the ground beneath the vehicle
    wanted = src.cfg.presets[preset].surfaces
    assert len(wanted) >= 2
    for name in wanted:
        assert (under == mat.ID[name]).mean() >= MATERIAL_SHARE_MIN, name
    assert np.isin(under, [mat.ID[n] for n in wanted]).all()


@pytest.mark.parametrize("preset", PRESETS)
def test_row_prior_does_not_solve_it(preset):
    scores, labels = [], []
    for s in samples(preset):
        ok = s.mask != 255
        rows = np.broadcast_to(np.arange(s.mask.shape[0])[:, None] / s.mask.shape[0], s.mask.shape)
        scores.append(rows[ok])
        labels.append(s.mask[ok])
    labels = np.concatenate(labels)
    assert 0.05 < labels.mean() < 0.95
    assert roc_auc_score(labels, np.concatenate(scores)) <= ROW_PRIOR_MAX


@pytest.mark.parametrize("preset", ["unpaved", "snowy"])
def test_lidar_ground_hits_land_on_traversable_pixels(preset):
    src = source(f"synthetic:{preset}@300")
    on, total = 0, 0
    for s in samples(preset):
        sc = s.scan
        trav = src.traversable[sc.material] & sc.slope_ok
        uv, _, _ = src.calibration.project(sc.points[trav])
        m = s.mask[uv[:, 1].astype(int), uv[:, 0].astype(int)]
        on += int((m == 1).sum())
        total += int((m != 255).sum())
    assert total > 1000
    assert on / total >= GT_CONSISTENCY_MIN


@pytest.mark.parametrize("preset", PRESETS)
def test_kiss_icp_drift_within_two_percent(preset):
    n = 200
    src = source(f"synthetic:{preset}@{n}", "drift")
    odo = Odometry(Config().odometry)
    path, worst, previous = 0.0, 0.0, None
    for i in range(n):
        f = src.frame(i, camera=False)
        est = odo.update(f)
        if previous is not None:
            path += float(np.linalg.norm(f.gt_pose[:3, 3] - previous))
        previous = f.gt_pose[:3, 3]
        worst = max(worst, float(np.linalg.norm(est[:3, 3] - f.gt_pose[:3, 3])))
    assert path > 50
    assert worst / path <= DRIFT_MAX


def image_stats(preset: str) -> np.ndarray:
    imgs = np.stack([s.image for s in samples(preset)]).astype(np.float64)
    gray = imgs.mean(axis=-1)
    return np.array([*imgs.mean(axis=(0, 1, 2)), gray.mean(), gray.std(axis=(1, 2)).mean()])


def test_presets_look_different():
    stats = {p: image_stats(p) for p in PRESETS}
    for a, b in itertools.combinations(PRESETS, 2):
        assert np.linalg.norm(stats[a] - stats[b]) > STAT_MARGIN, (a, b)


@pytest.mark.parametrize("preset", PRESETS)
def test_airborne_returns_only_in_snow_and_rain(preset):
    fractions, ranges = [], []
    for s in samples(preset):
        air = s.scan.material == mat.AIR
        fractions.append(air.mean())
        ranges.append(np.linalg.norm(s.scan.points[air, :3], axis=1))
    fraction = float(np.mean(fractions))
    if preset in ("snowy", "rainy"):
        r = np.concatenate(ranges)
        assert 0.005 <= fraction <= 0.03
        assert r.min() >= 0.9 and r.max() <= 10.1
    else:
        assert fraction == 0.0


def test_schedule_changes_condition_on_one_route():
    src = source("synthetic:unpaved,snowy,night@5", "small")
    assert len(src) == 15
    frames = [src.read(i) for i in (4, 5, 10)]
    assert [f.condition for f in frames] == ["unpaved", "snowy", "night"]
    step = np.linalg.norm(frames[1].gt_pose[:3, 3] - frames[0].gt_pose[:3, 3])
    assert step == pytest.approx(Config().synthetic.speed_mps / src.rate_hz, rel=0.05)
    assert frames[2].image.mean() < frames[0].image.mean() < frames[1].image.mean()


def test_window_stays_bounded():
    src = source("synthetic:unpaved@3000", "small")
    for i in (0, 600, 1500):
        src.simulate(i, camera=False)
    assert len(src.world._tiles) == src.cfg.terrain.window_tiles**2


def test_kitti_layout_round_trip(tmp_path):
    pytest.importorskip("online_trav.sources.kitti")
    out = tmp_path / "drive"
    sets = [
        "synthetic.camera.height=48",
        "synthetic.camera.width=128",
        "synthetic.lidar.azimuth_steps=256",
        "synthetic.terrain.window_tiles=3",
    ]
    cmd = [
        sys.executable,
        str(REPO / "tools" / "make_synthetic.py"),
        str(out),
        "--source",
        "synthetic:rainy@20",
        "--frames",
        "3",
    ]
    subprocess.run(cmd + [a for s in sets for a in ("--set", s)], check=True, cwd=REPO)
    direct = source("synthetic:rainy@20", "small")
    kitti = open_source(f"kitti:{out}", small_config())
    assert len(kitti) == 3
    np.testing.assert_allclose(kitti.calibration.K, direct.calibration.K)
    np.testing.assert_allclose(
        kitti.calibration.T_cam_lidar, direct.calibration.T_cam_lidar, atol=1e-12
    )
    assert kitti.has_ground_truth and kitti.has_poses
    for i in range(3):
        a, b = direct.read(i), kitti.read(i)
        assert np.array_equal(a.image, b.image)
        assert np.array_equal(a.scan, b.scan)
        assert b.time == pytest.approx(a.time, abs=1e-6)
        # what prequential figures and deskewing need comes back too
        assert np.array_equal(a.gt_mask, b.gt_mask) and b.condition == a.condition == "rainy"
        np.testing.assert_allclose(b.point_times, a.point_times, atol=1e-7)
        np.testing.assert_allclose(b.gt_pose, a.gt_pose, atol=1e-12)
    (out / "conditions.txt").write_text("rainy\n")
    with pytest.raises(SourceError, match="1 lines for 3 images"):
        open_source(f"kitti:{out}", small_config())


def test_kiss_icp_in_a_child_process_gives_the_inline_poses_and_reports_failures():
    src = source("synthetic:unpaved@12", "drift")
    frames = [src.frame(i, camera=False) for i in range(12)]
    inline = Odometry(Config().odometry)
    child = Odometry(Config().odometry, child_process=True, nice=3)
    try:
        for f in frames:
            assert np.allclose(inline.update(f), child.update(f), atol=1e-9)
        if sys.platform.startswith("linux"):  # it runs nicer than its parent
            niceness = os.getpriority(os.PRIO_PROCESS, child.icp._process.pid)
            assert niceness == min(19, os.getpriority(os.PRIO_PROCESS, 0) + 3)
        with pytest.raises(RuntimeError):  # KISS-ICP's own error, raised here
            child.icp.register_frame(np.zeros((5, 2)), np.empty(0))
        assert np.allclose(child.icp.last_pose, inline.icp.last_pose)  # still usable
    finally:
        child.close()
    assert child.icp._process.returncode == 0


def test_a_scan_stride_registers_every_nth_scan_and_carries_the_poses_between():
    """``odometry.scan_stride`` 2: KISS-ICP registers the first two scans (the second gives
    the motion to carry on at), then every second one, and every scan still gets a pose,
    within 25 cm of the poses from every scan registered over 24 frames (7 m; the two
    registrations drift apart by most of that)."""
    src = source("synthetic:unpaved@24", "drift")
    frames = [src.frame(i, camera=False) for i in range(24)]
    every = Odometry(Config().odometry)
    strided = Odometry(Config().odometry.model_copy(update={"scan_stride": 2}))
    registered = []
    register = strided.icp.register_frame
    strided.icp.register_frame = lambda *a: (registered.append(len(registered)), register(*a))
    gaps = []
    for f in frames:
        before = len(registered)
        pose = strided.update(f)
        assert pose is not None and pose.shape == (4, 4)
        gaps.append(float(np.linalg.norm(pose[:3, 3] - every.update(f)[:3, 3])))
        assert (len(registered) > before) == (f.index < 2 or f.index % 2 == 1)
    assert len(registered) == 13
    assert max(gaps) < 0.25


def test_binned_deskew_moves_returns_where_kiss_icp_does():
    """deskew.deskew against KISS-ICP's own deskew (its preprocessor, no range limit) on a
    sweep's returns and times: within 5 mm for motions up to 2 m and 10 degrees a sweep;
    no motion, or one time for every return, leaves the returns as they are."""
    from kiss_icp.preprocess import get_preprocessor
    from scipy.spatial.transform import Rotation

    from online_trav.deskew import deskew
    from online_trav.odometry import kiss_config

    frame = source("synthetic:unpaved@1", "drift").frame(0, camera=False)
    points = np.ascontiguousarray(frame.scan[:, :3], dtype=np.float64)
    times = frame.point_times.astype(np.float64)
    settings = kiss_config(Config().odometry)
    settings.data.max_range, settings.data.min_range = 1e9, 0.0
    kiss = get_preprocessor(settings)
    rng = np.random.default_rng(0)
    for _ in range(4):
        delta = np.eye(4)
        delta[:3, :3] = Rotation.from_rotvec(rng.uniform(-0.1, 0.1, 3)).as_matrix()
        delta[:3, 3] = rng.uniform(-2.0, 2.0, 3)
        ours, theirs = deskew(points, times, delta), kiss.preprocess(points, times, delta)
        assert np.abs(theirs - points).max() > 0.5  # the motion moves returns
        assert np.abs(ours - theirs).max() < 5e-3
    assert np.array_equal(deskew(points, times, np.eye(4)), points)
    assert deskew(points, np.zeros(len(points)), delta) is points


def test_a_fraction_of_a_rigid_motion_composes_back_to_it():
    """deskew.power, which shares a strided step out among its scans: two halves make the
    whole, and a fraction agrees with the matrix exponential of the scaled logarithm, for
    turns from a microradian to a radian."""
    from scipy.linalg import expm, logm
    from scipy.spatial.transform import Rotation

    from online_trav.deskew import power

    for angle in (1e-6, 1e-4, 1e-2, 1.0):
        pose = np.eye(4)
        pose[:3, :3] = Rotation.from_rotvec(angle * np.array([0.6, -0.48, 0.64])).as_matrix()
        pose[:3, 3] = [1.5, -0.2, 0.05]
        half = power(pose, 0.5)
        assert np.allclose(half @ half, pose, atol=1e-12)
        assert np.allclose(power(pose, 0.3), expm(0.3 * logm(pose).real), atol=1e-10)


def test_drift_figures_of_known_errors():
    """odometry.Drift: path from the true positions; worst, last and RMSE of the errors."""
    drift = Drift()
    assert drift.summary() is None
    for x, error in ((0.0, 0.0), (3.0, 3.0), (6.0, 4.0)):
        truth, estimate = np.eye(4), np.eye(4)
        truth[0, 3], estimate[0, 3] = x, x + error
        drift.add(estimate, truth)
    drift.add(None, np.eye(4))  # a frame without an estimate is not counted
    figures = drift.summary()
    assert figures["frames"] == 3 and figures["path_m"] == 6.0
    assert figures["worst_error_m"] == 4.0 and figures["final_error_m"] == 4.0
    assert figures["worst_error_per_path"] == 4.0 / 6.0
    assert figures["rmse_m"] == round(np.sqrt(25 / 3), 4)
