"""The GPU path beside the CPU: the predictor's frames a second and the trainer's head and
encoder steps a second on each device, in one short run for a machine with a GPU.

Usage: python tools/bench_device.py [--devices cpu cuda] [--frames 60] [--steps 40]
       [--set key=value ...] [--out bench_results/device.json]

For each device (default: the CPU, and the GPU where torch sees one) and each kind of
score, the predictor scores ``--frames`` frames of the synthetic world as the stream's
predictor does (a published snapshot, ``Predictor.predict``): ``branch``, the default
score (the local branch alone: ONNX Runtime on the CPU, torch on the GPU), and ``cells``
(``model.local_share`` 0.5: the encoder and flow read too, the paper's network, which a
GPU is for). Then ``tools/bench_heads.py``'s trainer steps on cached features, on that
device. The CPU runs on ``online.foreground_threads`` / one trainer thread, as a stream's
would. Figures are medians; the JSON holds them side by side.
"""

from __future__ import annotations

import argparse
import itertools
import statistics
from pathlib import Path

import torch
from bench_heads import one_run  # tools/ is on sys.path when run as a script
from bench_model import timed
from bench_output import emit
from tqdm import tqdm

from online_trav.config import load_config
from online_trav.learning.device import resolve_device
from online_trav.model import TravModel
from online_trav.online.predictor import Predictor
from online_trav.online.snapshots import SnapshotBoard, SnapshotInfo
from online_trav.sources import open_source

SCORES = {"branch": [], "cells": ["model.local_share=0.5"]}
"""The kinds of score timed: overrides of each."""


def predictor_hz(config, images: list, device: torch.device) -> dict:
    """Frames a second of the stream's predictor on ``device`` (its output is on the
    host, so each frame's GPU work is complete when it returns)."""
    model = TravModel(config.model).to(device)
    board = SnapshotBoard(config.online.predictor_runtime, config.online.foreground_threads)
    board.publish(model, SnapshotInfo(version=1))
    predictor = Predictor(board, config.online.traced_predictor)
    predictor.warm_up(images[0])
    frames = itertools.cycle(images)
    median = statistics.median(timed(lambda: predictor.predict(next(frames)), len(images), 3))
    return {"predict_ms_p50": round(1e3 * median, 2), "predictor_hz": round(1 / median, 1)}


def one_device(name: str, args, images: list) -> dict:
    device = resolve_device(name)
    out: dict = {"device": str(device)}
    if device.type == "cuda":
        out["gpu"] = torch.cuda.get_device_name(device)
    for kind, extra in SCORES.items():
        config = load_config(
            None, ["online.min_frames=1", f"online.device={name}", *args.overrides, *extra]
        )
        torch.set_num_threads(config.online.foreground_threads)
        figures = predictor_hz(config, images, device)
        torch.set_num_threads(config.online.trainer_threads)
        steps = one_run(config, args.cache_frames, args.steps)
        figures["head_steps_per_s"] = round(1 / steps["head_step_s"], 2)
        figures["encoder_steps_per_s"] = round(1 / steps["encoder_step_s"], 3)
        out[kind] = figures
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    default_devices = ["cpu", "cuda"] if torch.cuda.is_available() else ["cpu"]
    parser.add_argument("--devices", nargs="+", default=default_devices)
    parser.add_argument("--frames", type=int, default=60, help="frames the predictor scores")
    parser.add_argument("--cache-frames", type=int, default=40, help="frames the trainer has")
    parser.add_argument("--steps", type=int, default=40, help="head steps timed")
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--out", type=Path, default=Path("bench_results/device.json"))
    args = parser.parse_args()
    config = load_config(None, args.overrides)
    frames = open_source("synthetic:unpaved", config, stop=args.frames)
    images = [f.image for f in tqdm(frames, total=args.frames, desc="frames", leave=False)]
    results = [
        one_device(name, args, images)
        for name in tqdm(args.devices, desc="devices", unit="device")
    ]
    emit({"frames": args.frames, "steps": args.steps, "devices": results}, args.out)


if __name__ == "__main__":
    main()
