"""Write a synthetic sequence to disk in the KITTI raw layout, with masks and poses.

    python tools/make_synthetic.py OUT_DIR [--source synthetic:unpaved@300] [--frames N]
        [--config FILE] [--set dotted.key=value ...]

OUT_DIR becomes a drive folder readable as ``kitti:OUT_DIR``:

    image_02/data/%010d.png          camera images (RGB PNG)
    image_02/timestamps.txt          one KITTI time stamp per frame
    velodyne_points/data/%010d.bin   scans, float32 x y z intensity
    velodyne_points/times/%010d.npy  per-point times, seconds since the sweep's start
    gt_mask/data/%010d.png           ground truth: 1 traversable, 0 not, 255 ignore
    poses.txt                        T_world_lidar per frame, 12 numbers (rows of 3x4)
    conditions.txt                   preset of each frame
    calib_cam_to_cam.txt             P_rect_02 = [K | 0], R_rect_00 = I
    calib_velo_to_cam.txt            R, T = T_cam_lidar
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
from pathlib import Path

import cv2
import numpy as np

from online_trav.config import load_config
from online_trav.frames import Calibration
from online_trav.sources import open_source

EPOCH = dt.datetime(2011, 9, 26)
"""Date written into timestamps.txt (the readers use times relative to the first line)."""


def _numbers(values: np.ndarray) -> str:
    return " ".join(f"{v:.17g}" for v in np.asarray(values, dtype=np.float64).ravel())


def write_calibration(out: Path, calib: Calibration) -> None:
    P = np.concatenate([calib.K, np.zeros((3, 1))], axis=1)
    size = f"{calib.width} {calib.height}"
    (out / "calib_cam_to_cam.txt").write_text(
        f"S_rect_02: {size}\nP_rect_02: {_numbers(P)}\nR_rect_00: {_numbers(np.eye(3))}\n"
    )
    T = calib.T_cam_lidar
    (out / "calib_velo_to_cam.txt").write_text(
        f"R: {_numbers(T[:3, :3])}\nT: {_numbers(T[:3, 3])}\n"
    )


def _stamp(seconds: float) -> str:
    t = EPOCH + dt.timedelta(seconds=seconds)
    return t.strftime("%Y-%m-%d %H:%M:%S.") + f"{round(seconds * 1e9) % 1_000_000_000:09d}"


def write_sequence(spec: str, out: Path, frames: int | None, config) -> dict:
    """Write ``frames`` frames (all when None) of ``spec``; returns a summary."""
    source = open_source(spec, config, stop=frames)
    folders = {
        "image": out / "image_02" / "data",
        "scan": out / "velodyne_points" / "data",
        "times": out / "velodyne_points" / "times",
        "mask": out / "gt_mask" / "data",
    }
    for folder in folders.values():
        folder.mkdir(parents=True, exist_ok=True)
    write_calibration(out, source.calibration)
    stamps, poses, conditions = [], [], []
    for frame in source.frames(skip_bad=False):
        name = f"{frame.index:010d}"
        cv2.imwrite(str(folders["image"] / f"{name}.png"), frame.image[..., ::-1])
        cv2.imwrite(str(folders["mask"] / f"{name}.png"), frame.gt_mask)
        frame.scan.astype(np.float32).tofile(folders["scan"] / f"{name}.bin")
        np.save(folders["times"] / f"{name}.npy", frame.point_times)
        stamps.append(_stamp(frame.time))
        poses.append(_numbers(frame.gt_pose[:3]))
        conditions.append(frame.condition)
    for sub in ("image_02", "velodyne_points"):
        (out / sub / "timestamps.txt").write_text("\n".join(stamps) + "\n")
    (out / "poses.txt").write_text("\n".join(poses) + "\n")
    (out / "conditions.txt").write_text("\n".join(conditions) + "\n")
    return {"source": spec, "out": str(out), "frames": len(stamps)}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("out", type=Path, help="drive folder to write")
    parser.add_argument("--source", default="synthetic:unpaved", help="synthetic spec")
    parser.add_argument("--frames", type=int, default=None, help="frames to write (default all)")
    parser.add_argument("--config", default=None, help="YAML config preset")
    parser.add_argument(
        "--set",
        dest="overrides",
        action="append",
        default=[],
        help="config override dotted.key=value (repeatable)",
    )
    args = parser.parse_args()
    if not args.source.startswith("synthetic:"):
        parser.error(f"--source {args.source!r} is not a synthetic: spec")
    config = load_config(args.config, args.overrides)
    print(json.dumps(write_sequence(args.source, args.out, args.frames, config)))


if __name__ == "__main__":
    main()
