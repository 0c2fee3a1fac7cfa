"""Benchmark of the model: one training step (default batch and crop, two views each) and
``score`` latency for one image (default working size), median of repeated runs, JSON out.

    python tools/bench_model.py [--config FILE] [--set k=v] [--image-size H W] [--runs 20]
"""

from __future__ import annotations

import argparse
import platform
import statistics
import time
from collections.abc import Callable
from pathlib import Path

import torch
from bench_output import emit  # tools/ is on sys.path when run as a script

from online_trav.config import load_config
from online_trav.learning.step import train_step
from online_trav.model import TravModel
from online_trav.model.preprocess import working_size


def timed(fn: Callable[[], object], runs: int, warmup: int) -> list[float]:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(runs):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return times


def summary(times: list[float]) -> dict:
    return {
        "median_ms": 1000 * statistics.median(times),
        "min_ms": 1000 * min(times),
        "max_ms": 1000 * max(times),
        "runs": len(times),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=None)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument(
        "--image-size",
        type=int,
        nargs=2,
        default=(192, 512),
        metavar=("H", "W"),
        help="raw frame size (default: the synthetic camera)",
    )
    parser.add_argument("--runs", type=int, default=20)
    parser.add_argument("--train-runs", type=int, default=20)
    parser.add_argument("--warmup", type=int, default=2)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--out", type=Path, default=None, help="write the JSON here too")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    config = load_config(args.config, args.overrides)
    torch.manual_seed(0)
    model = TravModel(config.model)
    h, w = args.image_size
    image = torch.randint(0, 256, (h, w, 3), dtype=torch.uint8).numpy()
    score_times = timed(lambda: model.score(image), args.runs, args.warmup)

    work = working_size(h, w, config.model.image_height, config.model.output_stride)
    n = config.train.batch_size
    images = [torch.rand(3, *work) for _ in range(n)]
    masks = [(torch.rand(*work) < 0.3).to(torch.uint8) for _ in range(n)]
    optimizer = torch.optim.Adam(model.parameters(), lr=config.train.lr)
    gen = torch.Generator().manual_seed(0)
    model.train()

    def step() -> None:
        losses = train_step(model, images, masks, config, gen, torch.device("cpu"))
        optimizer.zero_grad(set_to_none=True)
        losses["total"].backward()
        optimizer.step()

    train_times = timed(step, args.train_runs, args.warmup)
    result = {
        "backbone": config.model.backbone,
        "output_stride": config.model.output_stride,
        "threads": args.threads,
        "cpu": platform.processor() or platform.machine(),
        "score": {"image_size": [h, w], "working_size": list(work), **summary(score_times)},
        "train_step": {
            "batch": n,
            "views": 2 * n,
            "crop": config.augment.crop_size,
            **summary(train_times),
        },
    }
    emit(result, args.out)


if __name__ == "__main__":
    main()
