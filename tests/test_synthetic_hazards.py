"""Hazards on the route (issue 38): placed on the trail, marked untraversable, passed with
clearance, never labelled; meadows and sharper bends; off by default and by ``?hazards=0``.

A small camera and LiDAR keep each rendered frame in tens of milliseconds.
"""

from __future__ import annotations

import functools

import numpy as np
import pytest

from online_trav.config import Config
from online_trav.labeling.labeler import Labeler
from online_trav.odometry import Drift, Odometry
from online_trav.sources import SourceError, open_source
from online_trav.sources.synthetic import materials as mat

SPEC = "synthetic:unpaved@400?seed=1&hazards=1"
HAZARD_LABEL_SHARE_MAX = 0.01
"""At this test's small camera and 256-step LiDAR 0.46 % of the positives fell on hazards
(0.03 % at full resolution, docs/measurements.md); a path driven straight through them
put 2.0 % there."""
DRIFT_MAX = 0.02


def small_config() -> Config:
    cfg = Config()
    cfg.synthetic.camera.height = 96
    cfg.synthetic.camera.width = 256
    cfg.synthetic.lidar.azimuth_steps = 256
    cfg.synthetic.terrain.window_tiles = 3
    return cfg


@functools.cache
def source(spec: str = SPEC):
    return open_source(spec, small_config())


def test_no_hazards_unless_asked():
    plain = source("synthetic:unpaved@400?seed=1")
    assert plain.hazards.hazards == []
    assert not plain.hazards.offset.any()
    assert plain.read(30).gt_hazards is None
    off = source("synthetic:unpaved@400?seed=1&hazards=off")
    assert off.hazards.hazards == []


def test_a_bad_switch_names_the_key():
    with pytest.raises(SourceError, match="hazards='maybe'"):
        open_source("synthetic:unpaved?hazards=maybe", small_config())


def test_hazards_lie_on_the_trail_of_every_kind_and_rate():
    src = source()
    hazards = src.hazards.hazards
    route_m = 400 * src.cfg.speed_mps / src.cfg.rate_hz
    on_route = [h for h in hazards if 0 < h.s < route_m]
    per_100m = 100 * len(on_route) / route_m
    assert 0.5 * src.cfg.hazards.per_100m <= per_100m <= 1.5 * src.cfg.hazards.per_100m
    assert {h.kind for h in hazards} == {"rock", "log", "puddle", "mud"}
    hw = src.cfg.trail.half_width_m
    assert all(abs(h.lateral) < hw for h in hazards)


def test_the_path_passes_each_hazard_with_clearance():
    """While either axle is alongside a hazard, the wheel track keeps ``clearance_m`` off
    its extent across the trail and stays on the trail."""
    src = source()
    cfg, v = src.cfg.hazards, src.vehicle
    trail, offset = src.trail, src.hazards.offset
    hw = src.cfg.trail.half_width_m
    half_track = v.track_width / 2
    assert np.abs(offset).max() + half_track <= hw - cfg.edge_margin_m + 1e-9
    for h in src.hazards.hazards:
        alongside = (trail.s >= h.s - h.half_length - v.front_axle_x) & (
            trail.s <= h.s + h.half_length - v.rear_axle_x
        )
        gap = np.abs(offset[alongside] - h.lateral) - h.half_width - half_track
        assert gap.min() >= cfg.clearance_m - 1e-6, h


def test_the_path_turns_smoothly():
    """The heading turns between two trail samples by at most the trail's own bend plus
    the swerve's (a smoothstep's curvature: 6 offset / swerve^2); a kink where two swerves
    met had made the yaw jump 8 degrees at once, and KISS-ICP lose 10 m in 90."""
    src = source()
    step = src.cfg.trail.sample_step_m
    swerve = 6 * np.abs(src.hazards.offset).max() / src.cfg.hazards.swerve_m**2 * step
    path_step = np.abs(np.diff(src.route.heading)).max()
    trail_step = np.abs(np.diff(src.trail.heading)).max()
    assert path_step <= 1.05 * (trail_step + swerve)


def test_hazard_pixels_are_untraversable_and_numbered():
    src = source()
    seen = set()
    for i in range(0, 400, 20):
        f = src.read(i)
        assert f.gt_hazards.shape == f.gt_mask.shape
        on = f.gt_hazards > 0
        assert not np.any(f.gt_mask[on] == 1)
        seen |= set(np.unique(f.gt_hazards[on]).tolist())
    assert len(seen) >= 3
    assert seen <= {h.number for h in src.hazards.hazards}


def test_wheel_labels_stay_off_the_hazards():
    """Labels from the true poses: the path passes beside every hazard, so positives on
    hazard pixels are only the top edge of a low rock or log that the path runs behind in
    a bend (the LiDAR's occlusion test misses it between two beams): a sliver."""
    src = source()
    labeler = Labeler(small_config(), stride=5)
    positives = on_hazard = 0
    for i in range(0, 200):
        frame = src.read(i)
        for labeled in labeler.push(frame, frame.gt_pose):
            positive = labeled.pu_mask == 1
            positives += int(positive.sum())
            on_hazard += int((positive & (labeled.frame.gt_hazards > 0)).sum())
    assert positives > 10_000
    assert on_hazard <= HAZARD_LABEL_SHARE_MAX * positives


def test_meadows_open_the_ground_around_the_route():
    src = source()
    plan = src.surfaces
    grid = np.arange(0.0, 120.0, 0.5)
    inside = grid[plan.openness(grid) >= 1.0]
    assert len(inside), "no meadow in the first 120 m of this seed"
    s = inside[len(inside) // 2]
    xy, heading = src.trail.point(float(s))
    normal = np.array([-np.sin(heading), np.cos(heading)])
    lateral = np.linspace(-8.0, 8.0, 65)
    fields, _ = src.terrain.fields(xy + lateral[:, None] * normal)
    material = src.terrain.classify(fields)
    assert np.all(material == mat.ID["grass"])


def test_bends_are_sharper_with_hazards():
    plain = source("synthetic:unpaved@400?seed=1")
    sharp = source()
    assert np.abs(sharp.trail.curvature).max() > 1.5 * np.abs(plain.trail.curvature).max()


def test_kiss_icp_tracks_through_the_swerves_and_bends():
    cfg = Config()
    cfg.synthetic.lidar.azimuth_steps = 512
    cfg.synthetic.terrain.window_tiles = 5
    src = open_source("synthetic:unpaved@200?hazards=1", cfg)  # the seed the drift tests use
    odometry, drift = Odometry(cfg.odometry), Drift()
    for i in range(200):
        frame = src.frame(i, camera=False)
        drift.add(odometry.update(frame), frame.gt_pose)
    summary = drift.summary()
    assert summary["path_m"] > 50
    assert summary["worst_error_per_path"] <= DRIFT_MAX
