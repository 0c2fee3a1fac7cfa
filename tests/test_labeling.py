"""Labeling (issue 4): buffer, contacts, denoising, occlusion, projection, labeler, CLI run.

Toy frames are ray-cast against a flat ground and boxes, so their scans, ground truth and
camera agree exactly; the KITTI drive checks the labeler on a real scan with a car ahead.
"""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from online_trav.config import Config, GroundConfig, SegmentsConfig, load_config
from online_trav.frames import IGNORE, Calibration, Frame
from online_trav.labeling import Labeler, label_frame
from online_trav.labeling.buffer import TrajectoryBuffer
from online_trav.labeling.contacts import LEFT, RIGHT, wheel_contacts
from online_trav.labeling.denoise import dror_keep
from online_trav.labeling.metrics import above_ground_share, positive_counts, precision_recall
from online_trav.labeling.occlusion import Region, occluded, spherical
from online_trav.labeling.projection import blank_mask, clip_near, draw_strips, strip_quads
from online_trav.labeling.segments import (
    grow_to_ground,
    grow_to_segments,
    level_segments,
    lidar_pixels,
    project_scan,
    row_pieces,
    segment_labels,
    trim_raised_segments,
)

GROUND_Z = -1.73
TRAIL_HALF_WIDTH = 1.5
HEIGHT, WIDTH = 240, 320
# camera at the LiDAR origin looking along x: camera x = -lidar y, y = -lidar z, z = lidar x
CALIB = Calibration(
    K=[[200.0, 0, 160.0], [0, 200.0, 120.0], [0, 0, 1]],
    T_cam_lidar=[[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0], [0, 0, 0, 1]],
    image_size=(HEIGHT, WIDTH),
)


def pose(x: float, y: float = 0.0, yaw_deg: float = 0.0) -> np.ndarray:
    c, s = np.cos(np.radians(yaw_deg)), np.sin(np.radians(yaw_deg))
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = x, y
    return T


def _bend() -> np.ndarray:
    """Straight to x = 12, a left quarter turn of radius 2, then straight along +y."""
    arc = np.radians(np.linspace(-90, 0, 5)[1:])
    poses = [pose(x) for x in np.arange(1.0, 13.0)]
    poses += [pose(12 + 2 * np.cos(a), 2 + 2 * np.sin(a), np.degrees(a) + 90) for a in arc]
    poses += [pose(14.0, y, 90.0) for y in np.arange(3.0, 17.0)]
    return np.array(poses)


STRAIGHT = np.array([pose(x) for x in np.arange(1.0, 31.0)])
BEND = _bend()
ROCK = (9.0, 10.5, 1.5, 8.0, GROUND_Z, 0.5)  # x0, x1, y0, y1, z0, z1: hides the bend's end


def raycast(dirs: np.ndarray, boxes) -> tuple[np.ndarray, np.ndarray]:
    """Range along unit ``dirs`` from the origin to the ground or a box (inf: nothing), and
    whether the hit is a box."""
    with np.errstate(divide="ignore", invalid="ignore"):
        t_ground = np.where(dirs[:, 2] < 0, GROUND_Z / dirs[:, 2], np.inf)
        t_box = np.full(len(dirs), np.inf)
        for box in boxes:
            lo, hi = np.array(box[0::2]), np.array(box[1::2])
            t1, t2 = lo / dirs, hi / dirs
            near = np.nanmax(np.minimum(t1, t2), axis=1)
            far = np.nanmin(np.maximum(t1, t2), axis=1)
            t_box = np.where((near <= far) & (near > 0), np.minimum(t_box, near), t_box)
    return np.minimum(t_ground, t_box), t_box < t_ground


def toy_scan(boxes=(), flakes: int = 0, seed: int = 0) -> np.ndarray:
    """A 64-beam scan of the toy world, with ``flakes`` airborne returns over the trail."""
    el, az = np.meshgrid(np.radians(np.linspace(-24, 2, 64)), np.radians(np.arange(-90, 90, 0.2)))
    el, az = el.ravel(), az.ravel()
    dirs = np.stack([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)], axis=1)
    rng_, _ = raycast(dirs, boxes)
    keep = rng_ < 60
    xyz = dirs[keep] * rng_[keep, None]
    rng = np.random.default_rng(seed)
    air = rng.uniform([4, -2, GROUND_Z + 0.3], [30, 2, 0.5], size=(flakes, 3))
    xyz = np.concatenate([xyz, air])
    return np.column_stack([xyz, np.zeros(len(xyz))]).astype(np.float32)


def toy_gt(boxes, path: np.ndarray) -> np.ndarray:
    """Ground truth of the camera image: ground within the trail's half width of the path
    traversable, boxes and other ground not, sky ignore."""
    from scipy.spatial import cKDTree

    v, u = np.mgrid[0:HEIGHT, 0:WIDTH]
    rays = np.stack([u - 160.0, v - 120.0, np.full(u.shape, 200.0)], -1).reshape(-1, 3)
    dirs = rays @ CALIB.T_cam_lidar[:3, :3]  # camera -> LiDAR directions
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True)
    t, on_box = raycast(dirs, boxes)
    gt = np.full(len(dirs), IGNORE, dtype=np.uint8)
    hit = np.isfinite(t)
    xy = path[:, :2, 3]
    dense = np.concatenate([np.linspace(a, b, 20) for a, b in zip(xy[:-1], xy[1:], strict=True)])
    dist, _ = cKDTree(np.vstack([[0.0, 0.0], dense])).query((dirs[hit] * t[hit, None])[:, :2])
    gt[hit] = (dist <= TRAIL_HALF_WIDTH) & ~on_box[hit]
    return gt.reshape(HEIGHT, WIDTH)


def toy_frame(
    index: int = 0, boxes=(), flakes: int = 0, scan: np.ndarray | None = None, path=STRAIGHT
) -> Frame:
    return Frame(
        index=index,
        time=index * 0.1,
        image=np.zeros((HEIGHT, WIDTH, 3), np.uint8),
        scan=toy_scan(boxes, flakes) if scan is None else scan,
        calibration=CALIB,
        gt_mask=toy_gt(boxes, path),
    )


def config(*overrides: str) -> Config:
    return load_config(None, ["labeling.horizon=30", *overrides])


def precision_of(labeled) -> float:
    return precision_recall(*positive_counts(labeled.pu_mask, labeled.frame.gt_mask))[0]


# --- contacts --------------------------------------------------------------------------


def test_contacts_follow_the_future_pose_into_the_current_frame():
    cfg = Config()
    v = cfg.vehicle
    here, there = pose(2.0, 1.0, 10.0), pose(7.0, 1.0, 10.0)
    contacts = wheel_contacts(here, np.array([here, there]), v, ["front", "rear"])
    assert contacts.shape == (2, 2, 2, 3)
    half = v.track_width / 2
    np.testing.assert_allclose(contacts[0, 0, LEFT], [v.front_axle_x, half, v.ground_z])
    np.testing.assert_allclose(contacts[1, 0, RIGHT], [v.rear_axle_x, -half, v.ground_z])
    # 5 m further along world x is 5 m along the rotated heading, seen from the first pose
    step = contacts[0, 1, LEFT] - contacts[0, 0, LEFT]
    np.testing.assert_allclose(step, [5 * np.cos(np.radians(10)), -5 * np.sin(np.radians(10)), 0],
                               atol=1e-9)


def test_unknown_axle_is_named():
    with pytest.raises(ValueError, match="middle"):
        wheel_contacts(np.eye(4), np.eye(4)[None], Config().vehicle, ["middle"])


# --- buffer ----------------------------------------------------------------------------


def _frames(n: int) -> list[Frame]:
    return [Frame(index=i, time=i * 0.1, image=None) for i in range(n)]


def test_buffer_emits_in_order_once_the_horizon_is_driven_and_flushes_the_rest():
    buf = TrajectoryBuffer(config("labeling.horizon=3").labeling)
    emitted = []
    for frame in _frames(6):
        out = buf.push(frame, pose(frame.index))
        emitted.append([r.frame.index for r in out])
    assert emitted == [[], [], [], [0], [1], [2]]
    rest = buf.flush()
    assert [r.frame.index for r in rest] == [3, 4, 5]
    assert [len(r.future) for r in rest] == [2, 1, 0]
    assert not any(r.complete for r in rest) and len(buf) == 0


def test_buffer_caps_in_seconds_and_metres_cut_the_future():
    buf = TrajectoryBuffer(config("labeling.max_seconds=0.25").labeling)
    out = [r for f in _frames(5) for r in buf.push(f, pose(f.index))]
    assert [r.frame.index for r in out] == [0, 1]
    assert len(out[0].future) == 2  # frames 1, 2 are within 0.25 s
    buf = TrajectoryBuffer(config("labeling.max_metres=1.5").labeling)
    out = [r for f in _frames(5) for r in buf.push(f, pose(0.5 * f.index))]
    assert len(out[0].future) == 3  # 0.5, 1.0, 1.5 m


def test_buffer_passes_poseless_frames_in_order_and_stays_bounded():
    buf = TrajectoryBuffer(config("labeling.horizon=5").labeling)
    order, sizes = [], []
    for f in _frames(200):
        out = buf.push(f, None if f.index % 7 == 3 else pose(f.index))
        order += [r.frame.index for r in out]
        sizes.append(len(buf))
    order += [r.frame.index for r in buf.flush()]
    assert order == list(range(200))
    assert max(sizes) == 5  # the horizon: nothing older than it is kept


def test_buffer_rejects_a_bad_pose_naming_the_frame():
    buf = TrajectoryBuffer(config().labeling)
    with pytest.raises(ValueError, match="frame 4"):
        buf.push(Frame(index=4, time=0.0, image=None), np.full((4, 4), np.nan))


# --- denoising and occlusion -----------------------------------------------------------


def test_dror_removes_isolated_airborne_returns_and_keeps_the_ground():
    cfg = config().labeling.denoise
    ground = toy_scan()[:, :3]
    flakes = toy_scan(flakes=300)[len(ground):, :3]
    keep = dror_keep(np.concatenate([ground, flakes]), cfg)
    assert keep[: len(ground)].mean() > 0.99
    assert keep[len(ground):].mean() < 0.3  # flakes close to the ground keep neighbours
    assert not dror_keep(ground[:2], cfg).any()  # too few points for any neighbour


def _occluded(contacts: np.ndarray, scan: np.ndarray) -> np.ndarray:
    cfg = config().labeling.occlusion
    c = spherical(contacts)
    region = Region.around(c, cfg)
    _, returns = region.select(scan)
    return occluded(region.relative(c), returns, region, cfg)


def test_flat_ground_does_not_occlude_itself_but_a_rock_does():
    ys = np.arange(0.0, 12.0, 0.5)
    contacts = np.column_stack([np.full(len(ys), 14.0), ys, np.full(len(ys), GROUND_Z)])
    assert not _occluded(contacts, toy_scan()).any()
    hidden = _occluded(contacts, toy_scan([ROCK]))
    # the sight line to (14, y) crosses the rock if y * x / 14 is in [y0, y1] for an x in [x0, x1]
    behind = (ys * ROCK[1] / 14.0 >= ROCK[2]) & (ys * ROCK[0] / 14.0 <= ROCK[3])
    assert behind.any() and not behind.all()
    np.testing.assert_array_equal(hidden, behind)


def test_region_selection_matches_the_plain_spherical_test():
    scan = toy_scan([ROCK], flakes=200)
    contacts = np.array([[8.0, 0.8, GROUND_Z], [20.0, -0.8, GROUND_Z]])
    region = Region.around(spherical(contacts), config().labeling.occlusion)
    idx, _ = region.select(scan)
    rel = region.relative(spherical(scan))
    brute = np.flatnonzero(
        (rel[:, 0] >= region.range_min) & (rel[:, 0] <= region.range_max)
        & (rel[:, 1] >= region.azimuth[0]) & (rel[:, 1] <= region.azimuth[1])
        & (rel[:, 2] >= region.elevation[0]) & (rel[:, 2] <= region.elevation[1])
    )
    np.testing.assert_array_equal(idx, brute)
    assert 0 < len(idx) < len(scan)


# --- projection ------------------------------------------------------------------------


def test_strip_is_broken_at_occluded_points_and_ignore_margins_win():
    cfg = config("labeling.ignore_bottom=0.1").labeling
    contacts = wheel_contacts(np.eye(4), STRAIGHT[:20], Config().vehicle, ["front"])
    visible = np.ones(contacts.shape[:3], bool)
    visible[0, 5, LEFT] = False
    quads = strip_quads(contacts, visible)
    assert len(quads) == 19 - 2  # the two quads touching the hidden point are dropped
    mask = blank_mask(CALIB.image_size, cfg)
    assert (mask[-24:] == IGNORE).all() and (mask[:-24] == 0).all()
    drawn = draw_strips(mask, CALIB, quads, cfg.near_m)
    assert drawn == np.count_nonzero(mask == 1) > 0
    assert (mask[-24:] == IGNORE).all()
    # the centre column is positive near and far, with a gap where the strip is broken
    column = mask[: HEIGHT - 24, WIDTH // 2]
    rows = np.flatnonzero(column == 1)
    assert np.diff(rows).max() > 1


def test_clip_near_keeps_only_the_part_in_front():
    quad = np.array([[-1, 1, -2.0], [1, 1, -2.0], [1, 1, 4.0], [-1, 1, 4.0]])
    clipped = clip_near(quad, 0.5)
    assert len(clipped) == 4 and clipped[:, 2].min() == pytest.approx(0.5)


# --- labeler ---------------------------------------------------------------------------


def test_strips_grow_over_the_surface_they_lie_on_and_no_further():
    """A strip down the middle of a brown trail labels the whole trail, not the green grass
    beside it; ignored pixels stay ignored, and a segment the strip barely touches stays
    unlabeled."""
    rng = np.random.default_rng(0)
    image = np.zeros((96, 128, 3), np.uint8)
    image[:, :] = (40, 110, 30)  # grass
    image[:, 40:88] = (120, 90, 60)  # the trail
    image = np.clip(image + rng.integers(-6, 7, image.shape), 0, 255).astype(np.uint8)
    mask = np.zeros((96, 128), np.uint8)
    mask[:, 56:72] = 1  # the wheel strip, a third of the trail
    mask[:, 30:40] = 0
    mask[:4] = IGNORE
    before = int((mask == 1).sum())
    added = grow_to_segments(image, mask, Config().labeling.segments)
    assert added > 0 and added == int((mask == 1).sum()) - before
    assert (mask[4:, 48:80] == 1).all()  # segments are made at a third of the size: edges blur
    assert (mask[4:, :36] == 0).all() and (mask[4:, 92:] == 0).all()
    assert (mask[:4] == IGNORE).all()
    strip = np.zeros((96, 128), np.uint8)
    strip[:, 56:72] = 1
    hit = np.zeros((96, 128), bool)
    hit[::8, ::8] = True
    raised = hit & (np.arange(128) > 76)[None, :]  # the LiDAR sees the trail's right part rise
    assert grow_to_segments(image, strip, Config().labeling.segments, (hit, raised)) == 0


def test_strips_lose_the_segments_the_lidar_sees_standing():
    """A strip drawn over a log (a segment whose returns are mostly raised) loses those
    pixels; the strip on the ground beside it, with no raised return, keeps its own."""
    image = np.zeros((64, 96, 3), np.uint8)
    image[:, :] = (40, 110, 30)  # grass
    image[20:30, 10:50] = (90, 60, 35)  # a log
    ids = segment_labels(image, Config().labeling.segments).astype(np.int32)
    mask = np.zeros((64, 96), np.uint8)
    mask[15:40, 30:70] = 1  # the strip, partly over the log
    hit = np.zeros((64, 96), bool)
    hit[::3, ::3] = True
    raised = hit.copy()
    raised[:20] = raised[30:] = False
    raised[:, 50:] = False  # only the log's returns rise
    share = Config().labeling.segments.trim_raised_share
    removed = trim_raised_segments(mask, (hit, raised), ids, share)
    assert removed > 0
    assert not mask[22:28, 32:48].any()  # segments are made at half size: edges blur
    assert mask[32:40, 30:70].all()


def test_lidar_pixels_mark_returns_above_the_wheels_ground_plane():
    """Returns on a plane through the contacts are hits, not raised; one 1 m above is."""
    calib = Calibration(K=np.array([[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]]),
                        T_cam_lidar=np.array([[0, -1, 0, 0], [0, 0, -1, 0], [1, 0, 0, 0],
                                              [0, 0, 0, 1]], float), image_size=(48, 64))
    contacts = np.array([[x, y, -1.7 + 0.02 * x] for x in (3.0, 8.0, 15.0) for y in (-0.8, 0.8)])
    ground = np.array([[6.0, 0.5, -1.7 + 0.12], [10.0, -1.0, -1.7 + 0.2]])
    xyz = np.vstack([ground, [[12.0, 0.0, -1.7 + 0.24 + 1.0]]])
    hit, raised = lidar_pixels(project_scan(xyz, calib), (48, 64), contacts, 0.3)
    assert hit.sum() == 3 and raised.sum() == 1


def _segment_patches(kinds: list, cfg: GroundConfig) -> tuple[np.ndarray, np.ndarray]:
    """Segments side by side (columns of the image) and a patch of 40 returns on each, 8 m
    ahead (``far``: beyond ``cfg.max_range_m``): level ground, a bank rising 30 degrees from
    the wheels' height, rocks as rough as a rock field, or water 0.2 m deeper than
    ``cfg.tolerance_m`` below them."""
    rng = np.random.default_rng(0)
    width = WIDTH // len(kinds)
    ids = np.repeat(np.arange(len(kinds)), width)[None].repeat(HEIGHT, 0)
    patches = []
    for segment, kind in enumerate(kinds):
        near = cfg.max_range_m + 5 if kind == "far" else 8.0
        y = -((segment + 0.5) * width - 160.0) * near / 200.0  # the segment's middle column
        dx, dy = rng.uniform(-0.5, 0.5, (2, 40))
        z = np.full(40, GROUND_Z) + {
            "bank": np.tan(np.radians(30.0)) * (dx + 0.5),
            "rough": rng.normal(0.0, 0.1, 40),
            "water": -cfg.tolerance_m - 0.2,
        }.get(kind, 0.0)
        patches.append(np.c_[near + dx, y + dy * 0.2, z])
    return ids, np.vstack(patches)


CONTACTS = np.array([[x, y, GROUND_Z] for x in (3.0, 6.0, 9.0) for y in (-0.8, 0.8)])


def test_only_segments_the_lidar_sees_level_and_smooth_near_the_wheels_are_ground():
    cfg = GroundConfig()
    ids, xyz = _segment_patches(["level", "bank", "rough", "water", "far"], cfg)
    level = level_segments(project_scan(xyz, CALIB), CONTACTS, ids, cfg)
    assert level.tolist() == [True, False, False, False, False]


def _ground_scene(colours: list, extra_returns: list = ()) -> tuple:
    """Level segments side by side, one per colour, and ``extra_returns`` (N x 3) beside
    their patches; the strips cover half of the first. ``grow_to_ground``'s arguments."""
    cfg, segments = GroundConfig(), SegmentsConfig()
    ids, xyz = _segment_patches(["level"] * len(colours), cfg)
    xyz = np.vstack([xyz, np.reshape(extra_returns, (-1, 3))])
    width = WIDTH // len(colours)
    image = np.zeros((HEIGHT, WIDTH, 3), np.uint8)
    for i, colour in enumerate(colours):
        image[:, i * width: (i + 1) * width] = colour
    mask = np.zeros((HEIGHT, WIDTH), np.uint8)
    mask[:, : width // 2] = 1
    scan = project_scan(xyz, CALIB)
    level = level_segments(scan, CONTACTS, ids, cfg)
    lidar = lidar_pixels(scan, (HEIGHT, WIDTH), CONTACTS, segments.max_height_m)
    return image, mask, level, lidar, ids, cfg, segments


def test_level_segments_of_the_driven_colour_are_grown_and_others_not():
    """Four segments: the strips' (dirt, mostly labeled), level grass of the same colour
    beside it, level grey gravel, and dirt-coloured ground with a raised return."""
    dirt, gravel, width = (120, 90, 60), (128, 128, 128), WIDTH // 4
    raised = [[8.0, -((3.5 * width) - 160.0) * 8.0 / 200.0, GROUND_Z + 1.0]]
    image, mask, *rest = _ground_scene([dirt, dirt, gravel, dirt], raised)
    mask[:10] = IGNORE
    added = grow_to_ground(image, mask, *rest)
    assert added == (HEIGHT - 10) * width  # the second segment, ignore left as it is
    assert (mask[10:, width: 2 * width] == 1).all() and (mask[:10] == IGNORE).all()
    assert not (mask[:, 2 * width:] == 1).any()
    assert (mask[10:, width // 2: width] == 0).all()  # the strips' own segment: not this rule's


def test_grey_ground_near_the_shadowed_trail_in_cielab_is_not_grown_by_its_hue():
    """Dirt in shade and grey gravel lie within the CIELAB distance of each other; their
    chromaticities do not, and only the dirt-coloured segment is grown."""
    dirt, gravel = (60, 52, 44), (52, 52, 52)
    lab = cv2.cvtColor(np.array([[dirt, gravel]], np.uint8), cv2.COLOR_RGB2LAB)[0].astype(float)
    assert np.linalg.norm(lab[0] - lab[1]) <= GroundConfig().max_colour_distance
    image, mask, *rest = _ground_scene([dirt, dirt, gravel, gravel])
    grow_to_ground(image, mask, *rest)
    width = WIDTH // 4
    assert (mask[:, width: 2 * width] == 1).all() and not (mask[:, 2 * width:] == 1).any()


@pytest.mark.parametrize("colour", [(200, 200, 204), (0, 0, 0)])
def test_on_grey_or_black_driven_ground_colour_grows_nothing(colour):
    """Snow, gravel, asphalt: a driven ground without hue cannot tell rock from grass; black
    has no hue at all."""
    image, mask, *rest = _ground_scene([colour, colour])
    assert grow_to_ground(image, mask, *rest) == 0


def test_row_pieces_judge_the_near_part_of_a_segment_apart_from_its_far_part():
    ids = np.zeros((HEIGHT, WIDTH), np.int64)
    ids[:, WIDTH // 2:] = 1
    pieces = row_pieces(ids, 4)
    assert len(np.unique(pieces)) == 8
    assert len(np.unique(pieces[:, : WIDTH // 2])) == 4
    assert (pieces[: HEIGHT // 4] != pieces[-1:]).all()
    assert (np.unique(pieces[:, : WIDTH // 2]) // 4 == 0).all()


def test_label_covers_the_trail_ahead_with_high_precision():
    labeled = label_frame(toy_frame(), pose(0), STRAIGHT, config())
    info = labeled.info
    assert info["reason"] is None and info["occluded"] == 0
    assert 0.01 < info["positive_fraction"] < 0.3
    assert precision_of(labeled) > 0.99
    assert labeled.pu_mask[HEIGHT - 5, WIDTH // 2] == 1 and labeled.pu_mask[HEIGHT - 5, 5] == 0


def test_occlusion_filter_keeps_the_strip_off_a_rock_the_trail_bends_behind():
    frame = toy_frame(boxes=[ROCK], path=BEND)
    on = label_frame(frame, pose(0), BEND, config())
    off = label_frame(frame, pose(0), BEND, config("labeling.occlusion.enabled=false"))
    assert on.info["occluded"] > 10 and off.info["occluded"] == 0
    assert precision_of(on) > 0.99
    assert precision_of(off) < precision_of(on) - 0.05


def test_denoising_keeps_contacts_that_snow_would_hide():
    frame = toy_frame(flakes=3000)
    on = label_frame(frame, pose(0), STRAIGHT, config())
    off = label_frame(frame, pose(0), STRAIGHT, config("labeling.denoise.enabled=false"))
    assert on.info["denoised"] > 500 and off.info["denoised"] == 0
    assert off.info["occluded"] > on.info["occluded"]
    assert on.info["positive_pixels"] > 1.05 * off.info["positive_pixels"]
    assert precision_of(on) > 0.99


@pytest.mark.parametrize(
    ("frame", "T", "future", "reason"),
    [
        (toy_frame(), None, STRAIGHT, "no pose"),
        (toy_frame(), pose(0), np.array([pose(-x) for x in range(1, 30)]), "leaves the image"),
        (toy_frame(scan=np.empty((0, 4), np.float32)), pose(0), STRAIGHT, "empty scan"),
        (Frame(index=0, time=0.0, image=np.zeros((4, 4, 3), np.uint8)), pose(0), STRAIGHT,
         "calibration"),
        (toy_frame(), pose(0), np.empty((0, 4, 4)), "future poses"),
    ],
)
def test_bad_input_gives_an_empty_label_with_a_reason(frame, T, future, reason):
    labeled = label_frame(frame, T, future, config())
    assert reason in labeled.info["reason"]
    assert not (labeled.pu_mask == 1).any()
    assert labeled.pu_mask.shape == (frame.image.shape[:2])


def test_labeler_streams_in_order_and_reports_partial_labels_at_the_end():
    cfg = config("labeling.horizon=10", "labeling.flush_min_future=3")
    labeler = Labeler(cfg)
    scan = toy_scan()
    out = []
    for i in range(15):
        frame = toy_frame(i, scan=scan)
        out += labeler.push(frame, None if i == 2 else pose(float(i)))
    assert [lf.frame.index for lf in out] == [0, 1, 2, 3, 4]
    assert "no pose" in out[2].info["reason"] and out[0].info["reason"] is None
    out += labeler.flush()
    assert [lf.frame.index for lf in out] == list(range(15))
    assert "partial" in out[11].info["reason"] and out[11].info["positive_pixels"] > 0
    assert "fewer than 3" in out[13].info["reason"]


# --- provisional labels (issue 25, point 2) -------------------------------------------


def test_buffer_emits_a_provisional_after_the_short_horizon_and_the_final_after_the_full():
    buf = TrajectoryBuffer(config("labeling.horizon=5").labeling, provisional=2)
    emitted = []
    for frame in _frames(8):
        out = buf.push(frame, pose(frame.index))
        emitted.append([(r.frame.index, r.provisional, len(r.future)) for r in out])
    # finals before provisionals, each in frame order; the provisional future is 2 poses
    assert emitted == [[], [], [(0, True, 2)], [(1, True, 2)], [(2, True, 2)],
                       [(0, False, 5), (3, True, 2)], [(1, False, 5), (4, True, 2)],
                       [(2, False, 5), (5, True, 2)]]
    rest = buf.flush()  # every frame waiting gets its final, provisional or not
    assert [(r.frame.index, r.provisional) for r in rest] == [(i, False) for i in range(3, 8)]
    for off in (0, 5, 9):  # off, and not below the horizon: today's emissions
        plain = TrajectoryBuffer(config("labeling.horizon=5").labeling, provisional=off)
        out = [r for f in _frames(8) for r in plain.push(f, pose(f.index))]
        assert [(r.frame.index, r.provisional) for r in out] == [(i, False) for i in range(3)]


def test_provisional_labels_are_label_frame_of_the_short_future_then_the_final_ones():
    cfg = config("labeling.horizon=10", "labeling.provisional_horizon=4")
    assert cfg.labeling.provisional_frames == 4
    assert config("labeling.provisional_horizon=30").labeling.provisional_frames == 0
    assert config("labeling.provisional_horizon=null").labeling.provisional_frames == 0
    with pytest.raises(ValueError, match="provisional_horizon"):
        config("labeling.provisional_horizon=-1")
    early, today, offline = Labeler(cfg, provisional=True), Labeler(cfg), Labeler(cfg)
    scan = toy_scan()
    frames = [toy_frame(i, scan=scan) for i in range(16)]
    mixed, finals, first_seen = [], [], {}
    for i, frame in enumerate(frames):
        out = early.push(frame, pose(float(i)))
        for lf in out:
            first_seen.setdefault((lf.frame.index, lf.provisional), i)
        mixed += out
        finals += today.push(frame, pose(float(i)))
        assert not any(lf.provisional for lf in offline.push(frame, pose(float(i))))
    mixed += early.flush()
    finals += today.flush()
    provisional = [lf for lf in mixed if lf.provisional]
    final = [lf for lf in mixed if not lf.provisional]
    assert [lf.frame.index for lf in provisional] == list(range(12))  # 4 later frames exist
    assert all(first_seen[(lf.frame.index, True)] == lf.frame.index + 4 for lf in provisional)
    assert all(first_seen.get((i, False), 16) == i + 10 for i in range(6))  # final: 10 later
    # the final labels are today's, and each provisional one is label_frame's of 4 poses
    assert [lf.frame.index for lf in final] == [lf.frame.index for lf in finals] == list(range(16))
    for a, b in zip(final, finals, strict=True):
        np.testing.assert_array_equal(a.pu_mask, b.pu_mask)
    short = label_frame(frames[3], pose(3.0), np.array([pose(x) for x in (4.0, 5, 6, 7)]), cfg)
    np.testing.assert_array_equal(provisional[3].pu_mask, short.pu_mask)
    assert provisional[3].info["future_poses"] == 4 and provisional[3].info["reason"] is None
    assert 0 < provisional[3].info["positive_pixels"] < final[3].info["positive_pixels"]


def test_a_frame_is_segmented_once_for_its_provisional_and_final_labels(monkeypatch):
    import online_trav.labeling.segments as segments_module

    calls = []
    segment = segments_module.segment_labels
    monkeypatch.setattr(
        segments_module, "segment_labels", lambda image, cfg: calls.append(1) or segment(image, cfg)
    )
    cfg = config("labeling.horizon=10", "labeling.provisional_horizon=4")
    labeler = Labeler(cfg, provisional=True)
    scan = toy_scan()
    labels = [lf for i in range(16) for lf in labeler.push(toy_frame(i, scan=scan), pose(float(i)))]
    labels += labeler.flush()
    grown = {lf.frame.index for lf in labels if "segments" in lf.info["timing_ms"]}
    assert len(labels) == 28 and grown  # 12 provisional, 16 final
    assert len(calls) == len(grown)  # one segmentation a frame, not one a label
    assert labeler._segments == {}  # nothing kept once every final label is made


def test_a_stride_labels_every_nth_frame_from_the_futures_of_all():
    every, second = (Labeler(config("labeling.horizon=6"), stride=n) for n in (1, 2))
    scan = toy_scan()
    labels = {1: [], 2: []}
    for i in range(14):
        frame = toy_frame(i, scan=scan)
        labels[1] += every.push(frame, pose(float(i)))
        labels[2] += second.push(frame, pose(float(i)))
    labels[1] += every.flush()
    labels[2] += second.flush()
    assert [lf.frame.index for lf in labels[2]] == list(range(0, 14, 2))
    resumed = Labeler(config("labeling.horizon=6"), stride=2)  # a stream resumed at frame 5
    again = [lf for i in range(5, 14) for lf in resumed.push(toy_frame(i, scan=scan), pose(i))]
    assert [lf.frame.index for lf in again + resumed.flush()] == [6, 8, 10, 12]
    by_index = {lf.frame.index: lf for lf in labels[1]}
    for lf in labels[2]:  # the odd frames' poses are still in the even frames' futures
        assert lf.info["future_poses"] == by_index[lf.frame.index].info["future_poses"]
        np.testing.assert_array_equal(lf.pu_mask, by_index[lf.frame.index].pu_mask)


def test_a_jump_after_a_provisional_label_leaves_the_final_one_empty_and_none_after_it():
    cfg = config("labeling.horizon=5", "labeling.provisional_horizon=2")
    labeler = Labeler(cfg, provisional=True)
    scan = toy_scan()
    out = []
    for i in range(20):  # 10 m/s along x, and a jump of 100 m at frame 8
        out += labeler.push(toy_frame(i, scan=scan), pose(i + (100.0 if i >= 8 else 0.0)))
    out += labeler.flush()
    final = [lf for lf in out if not lf.provisional]
    assert [lf.frame.index for lf in final] == list(range(20))
    broken = [lf.frame.index for lf in final if "odometry jump" in (lf.info["reason"] or "")]
    assert broken == [3, 4, 5, 6, 7, 8] and labeler.unlabeled_around_jumps == 6
    # frames 3..5 were labelled from 2 poses before the jump came; 6..8 waited for it
    provisional = {lf.frame.index: lf for lf in out if lf.provisional}
    assert sorted(provisional) == [i for i in range(18) if i not in (6, 7, 8)]
    assert all(provisional[i].info["positive_pixels"] > 0 for i in (3, 4, 5))


# --- KITTI -----------------------------------------------------------------------------


@pytest.fixture(scope="module")
def kitti_labels(kitti_dir):
    from online_trav.odometry import Odometry
    from online_trav.sources import open_source

    cfg = load_config("configs/kitti.yaml")
    odometry, labeler, out = Odometry(cfg.odometry), Labeler(cfg), []
    for frame in open_source(f"kitti:{kitti_dir}", cfg):
        out += labeler.push(frame, odometry.update(frame))
    return cfg, out + labeler.flush()


def test_kitti_positives_stay_off_the_car_ahead(kitti_labels):
    cfg, labels = kitti_labels
    labeled = [lf for lf in labels if lf.info["positive_pixels"]]
    assert len(labeled) >= 10
    assert sum(lf.info["occluded"] for lf in labeled[:3]) > 0  # the car hides the far contacts
    result = above_ground_share(labels, cfg.vehicle.ground_z)
    assert result["frames"] == len(labeled) and result["hit_positive_pixels"] > 1000
    assert result["share"] < 0.02


def test_label_command_writes_a_label_set_and_a_recording(kitti_dir, tmp_path):
    import shutil
    import subprocess

    from typer.testing import CliRunner

    from online_trav.cli import app
    from online_trav.labelset import LabelSet

    rrd, out = tmp_path / "label.rrd", tmp_path / "labels"
    args = ["label", f"kitti:{kitti_dir}", "--out", str(out), "-c", "configs/kitti.yaml",
            "--stop", "30", "--viz", f"save:{rrd}", "--set", "viz.max_points=5000"]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    summary = json.loads(result.output[result.output.index("{"):])
    assert summary["frames"] + summary["empty"] == 30
    assert summary["frames"] > 5 and summary["precision"] is None
    written = json.loads((out / "summary.json").read_text())
    assert len(written["per_frame"]) == summary["frames"] == written["frames"]
    assert written["positive_fraction"] == summary["positive_fraction"]
    labels = LabelSet(out)
    assert len(labels) == summary["frames"] and (labels.label(0) == 1).any()
    assert len(labels.poses) == summary["frames"]
    verify = subprocess.run([shutil.which("rerun"), "rrd", "verify", str(rrd)],
                            capture_output=True, text=True, timeout=120)
    assert verify.returncode == 0, verify.stderr


# --- synthetic world -------------------------------------------------------------------

PRESETS = ("unpaved", "snowy", "rainy", "paved", "night")
VARIANTS = {
    "on": [],
    "occlusion_off": ["labeling.occlusion.enabled=false"],
    "denoise_off": ["labeling.denoise.enabled=false"],
    "grown": ["labeling.segments.enabled=true"],
}


def _label_variants(spec: str, start: int, stop: int | None, horizon: int, stride: int = 1) -> dict:
    """Per variant and condition: [tp, fp, positive pixels] over the frames of ``spec``,
    labelled from the world's true poses so that only the filters differ: the wheel strips
    alone, but for ``grown``."""
    from online_trav.sources import open_source

    overrides = [f"labeling.horizon={horizon}", "labeling.segments.enabled=false"]
    labelers = {n: Labeler(load_config(None, overrides + o)) for n, o in VARIANTS.items()}
    counts = {n: {} for n in VARIANTS}

    def add(name, labeled):
        tp, fp, _ = positive_counts(labeled.pu_mask, labeled.frame.gt_mask)
        row = counts[name].setdefault(labeled.frame.condition, [0, 0, 0])
        row[0], row[1], row[2] = row[0] + tp, row[1] + fp, row[2] + labeled.info["positive_pixels"]

    for frame in open_source(spec, load_config(None, overrides), start, stop, stride):
        for name, labeler in labelers.items():
            for labeled in labeler.push(frame, frame.gt_pose):
                add(name, labeled)
    for name, labeler in labelers.items():
        for labeled in labeler.flush():
            add(name, labeled)
    return counts


@pytest.fixture(scope="module")
def five_presets() -> dict:
    return _label_variants("synthetic:" + ",".join(PRESETS) + "@30", 0, None, 30)


@pytest.mark.parametrize("preset", PRESETS)
def test_synthetic_precision_with_filters_on(five_presets, preset):
    tp, fp, positives = five_presets["on"][preset]
    assert positives > 10_000
    assert tp / (tp + fp) >= 0.99


@pytest.mark.parametrize("preset", PRESETS)
def test_synthetic_strips_grown_to_their_segments_gain_recall_at_high_precision(
    five_presets, preset
):
    """Growing the strips to their segments (the default) costs precision where snow or
    water merges the trail with its banks, and labels far more of the traversable ground."""
    tp, fp, positives = five_presets["grown"][preset]
    tp_strips, _, strips = five_presets["on"][preset]
    assert tp / (tp + fp) >= 0.94
    assert tp > 1.2 * tp_strips and positives > strips


@pytest.mark.parametrize("preset", ["snowy", "rainy"])
def test_synthetic_airborne_returns_cost_positives_without_denoising(five_presets, preset):
    with_denoise = five_presets["on"][preset][2]
    without = five_presets["denoise_off"][preset][2]
    assert without < 0.99 * with_denoise


def test_synthetic_trail_bending_behind_a_bush_needs_the_occlusion_filter():
    # frames 200-245 look at a bend behind a bush 20-30 m ahead: every 3rd frame, 34 of them
    # span the paper's 100-frame horizon
    counts = _label_variants("synthetic:unpaved", 200, 350, 34, stride=3)
    (tp_on, fp_on, _), = counts["on"].values()
    (tp_off, fp_off, _), = counts["occlusion_off"].values()
    assert fp_off > 1.3 * fp_on
    assert tp_on / (tp_on + fp_on) > tp_off / (tp_off + fp_off)
