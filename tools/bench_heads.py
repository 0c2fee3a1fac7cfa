"""Benchmark of the fast path alone: head steps per second on cached features, one torch
thread, beside an encoder step timed in the same run as the reference.

Usage: python tools/bench_heads.py [--frames 40] [--steps 60] [--runs 3] [--set key=value ...]
       [--out bench_results/heads.json]

It scores ``--frames`` synthetic frames with a fresh model to cache their features (with
random PU masks: the step's cost does not depend on the labels), then times head steps and
encoder steps on them. Figures are medians over runs; ``head_steps_per_frame_at_rate`` is
what one trainer core would give at the sensor rate if it took only head steps.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np
import torch
from bench_output import emit  # tools/ is on sys.path when run as a script
from tqdm import tqdm

from online_trav.config import load_config
from online_trav.model import TravModel
from online_trav.model.preprocess import to_working_size
from online_trav.online.features import feature_record
from online_trav.online.trainer import OnlineTrainer
from online_trav.sources import open_source
from replay import ReplayItem, ReplayMemory


def _filled_memory(path: Path, config, frames: int) -> ReplayMemory:
    """A replay memory of synthetic frames with features cached by a fresh model."""
    memory = ReplayMemory(path, capacity_frames=frames + 1)
    rng = np.random.default_rng(0)
    model = TravModel(config.model)
    for frame in tqdm(
        open_source("synthetic:unpaved", config, stop=frames),
        total=frames,
        desc="cache",
        unit="frame",
        leave=False,
    ):
        mask = rng.choice(np.array([0, 1], np.uint8), size=frame.image.shape[:2], p=[0.85, 0.15])
        image, mask = to_working_size(
            frame.image, mask, config.model.image_height, config.model.output_stride
        )
        _, features = model.score_with_features(image)
        memory.insert(
            ReplayItem(
                image=image,
                mask=mask,
                frame_index=frame.index,
                derived=feature_record(features[0].numpy(), mask, 0),
            )
        )
    return memory


def _timed(step, device: torch.device) -> float:
    """Seconds of one step, the GPU's queued work included (the trainer queues it on a
    stream of its own, so the whole device is waited for)."""
    start = time.perf_counter()
    step()
    if device.type == "cuda":
        torch.cuda.synchronize(device)
    return time.perf_counter() - start


def one_run(config, frames: int, steps: int) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-heads-") as run:
        memory = _filled_memory(Path(run) / "replay.db", config, frames)
        trainer = OnlineTrainer(config, memory, Path(run))
        head = [_timed(trainer.head_step, trainer.device) for _ in range(steps)]
        encoder = [_timed(trainer.encoder_step, trainer.device) for _ in range(max(3, steps // 20))]
        memory.close()
    return {
        "head_step_s": statistics.median(head[5:]),  # the first steps warm the allocator
        "encoder_step_s": statistics.median(encoder[1:]),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=40)
    parser.add_argument("--steps", type=int, default=60)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--out", type=Path, default=Path("bench_results/heads.json"))
    args = parser.parse_args()
    config = load_config(None, ["online.min_frames=1", *args.overrides])
    torch.set_num_threads(1)
    runs = [one_run(config, args.frames, args.steps) for _ in range(args.runs)]
    head_s = statistics.median(r["head_step_s"] for r in runs)
    encoder_s = statistics.median(r["encoder_step_s"] for r in runs)
    rate = config.synthetic.rate_hz
    emit(
        {
            "threads": 1,
            "head_batch_size": config.online.head_batch_size,
            "runs": runs,
            "head_steps_per_s": round(1 / head_s, 2),
            "goal_head_steps_per_s": 10.0,
            "encoder_steps_per_s": round(1 / encoder_s, 3),
            "head_steps_per_encoder_step": round(encoder_s / head_s, 1),
            "head_steps_per_frame_at_rate": round(1 / head_s / rate, 2),
        },
        args.out,
    )


if __name__ == "__main__":
    main()
