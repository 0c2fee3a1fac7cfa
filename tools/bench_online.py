"""Benchmark of online learning: foreground latency (frame in to score out) while the
background trainer runs, and the trainer's steps per second, on a synthetic stream.

Usage: python tools/bench_online.py [--source synthetic:unpaved] [--frames 250] [--runs 3]
       [--set key=value ...] [--out bench_results/online.json]

Each run is repeated with a trainer that never steps, so one report holds the foreground
time per frame split into prediction, prequential evaluation, odometry, labeling, replay
insert and viewer (p50/p95, ``foreground_ms``), with and without the trainer beside it. It
runs on ``online.device`` (the GPU when torch sees one).

The runs without the trainer also give what the foreground costs the machine:
``foreground_cpu_ms_per_frame``, the CPU time of the process and of its KISS-ICP child over
the measured frames, split by thread (the predictor on the main thread, less the source's
reading; the odometry and bookkeeping threads; torch's worker pool; the KISS-ICP process).
Wall times overlap and include waits; CPU time is what the trainer cannot have. The
speed of a shared machine moves by half from one minute to the next, so each of those runs
also times a fixed reference workload (``reference_cpu_ms``: numpy, OpenCV and torch work
of the foreground's kinds, the same in every version of the code) before and after it, and
``foreground_cpu_per_reference`` divides the one by the other: compare code by that.

Frames are pushed at the sensor rate (as on a vehicle, with the session's real-time pacing
settings: bookkeeping threads, a nice trainer), so the trainer has the time between
frames; latency percentiles and rates are medians over runs. For each kind of step (head
steps on cached features, encoder steps on images) it prints the rate of one step
(``*_step_rate``, from the median step time), the steps the trainer took per second of wall
time while it ran (``*_steps_per_s``) and those divided by the sensor rate
(``*_steps_per_frame``): the real-time pace to give lockstep runs, as ``--lockstep HEAD
--encoder-steps ENCODER`` (``--lockstep ENCODER`` with adapt full). Per second of wall time,
not per frame streamed: the synthetic renderer alone runs below the sensor rate here, and
the trainer's share of the machine does not depend on how fast frames come.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import threading
import time
from pathlib import Path

import cv2
import numpy as np
import psutil
import torch
from bench_output import emit  # tools/ is on sys.path when run as a script
from tqdm import tqdm

from online_trav.config import load_config
from online_trav.online.pacing import RealtimePacer
from online_trav.online.session import Session
from online_trav.online.stats import stage_percentiles
from online_trav.sources import open_source


def one_run(source: str, frames: int, config, rate_hz: float, train: bool, first: int) -> dict:
    """One paced stream. With ``train`` the figures count from the trainer's first step
    (about frame 110, once labels exist; hence 250 frames by default); without, the trainer
    never becomes ready and they count from frame ``first``."""
    reference = None
    if not train:  # the same session and foreground work, with a trainer that never steps
        config = config.model_copy(deep=True)
        config.online.min_frames = 10**9
        reference = reference_cpu_ms()
    with tempfile.TemporaryDirectory(prefix="bench-online-") as run:
        session = Session(config, Path(run), realtime=True)
        pacer = RealtimePacer(stale_after_s=float("inf"))
        latencies, start, reading_s = [], None, 0.0
        src = open_source(source, config, stop=frames)
        frames_in = iter(src)
        for _ in tqdm(range(len(src)), desc="bench", unit="frame", leave=False):
            began = time.thread_time()
            frame = next(frames_in)
            read = time.thread_time() - began
            if session.stats.first_push is None:  # the predictor's trace, as stream does it
                session.warm_up(frame)
            pacer.wait(frame.time)
            prediction = session.push(frame)
            trainer = session.trainer
            if start is None and (trainer.steps > 0 if train else frame.index >= first):
                start = {"time": time.monotonic(), "head": trainer.head_steps,
                         "encoder": trainer.encoder_steps, "frame": session.stats.frames - 1,
                         "cpu": cpu_by_thread()}
            elif start is not None:
                reading_s += read
            if start is not None:
                latencies.append(prediction.latency_ms)
        session.drain()  # the last frames' bookkeeping, so that its CPU is all counted
        cpu_at_end = cpu_by_thread()
        wall = time.monotonic() - start["time"]
        stages = stage_percentiles(session.stats.stage_ms, start["frame"])
        device = str(session.trainer.device)
        summary = session.close()
    lat = np.array(latencies)
    out = {
        "p50": float(np.percentile(lat, 50)),
        "p95": float(np.percentile(lat, 95)),
        "measured_frames": len(lat),
        "first_measured_frame": start["frame"],
        "foreground_ms": stages,
        "device": device,
    }
    if not train:
        cpu = cpu_per_frame(start["cpu"], cpu_at_end, reading_s, len(lat) - 1)
        reference = (reference + reference_cpu_ms()) / 2
        out |= {"foreground_cpu_ms_per_frame": cpu, "reference_cpu_ms": round(reference, 3),
                "foreground_cpu_per_reference": round(cpu["total"] / reference, 3)}
    for kind in ("head", "encoder"):
        steps = summary[f"{kind}_steps"] - start[kind]
        out |= {
            f"{kind}_steps": steps,
            f"{kind}_step_rate": summary[f"{kind}_steps_per_s"],  # 1 / median step time
            f"{kind}_steps_per_s": steps / wall,
            f"{kind}_steps_per_frame": steps / wall / rate_hz,
        }
    return out


def reference_cpu_ms(repeats: int = 5) -> float:
    """CPU ms of a fixed workload on this thread (sorting, blurring, colour conversion, a
    small convolution, a bincount), the median of ``repeats``: the machine's speed now."""
    rng = np.random.default_rng(0)
    values, image = rng.random(200_000), rng.integers(0, 256, (192, 512, 3), dtype=np.uint8)
    batch = torch.from_numpy(rng.random((1, 16, 112, 304), dtype=np.float32))
    weight = torch.from_numpy(rng.random((16, 16, 3, 3), dtype=np.float32))
    ids = rng.integers(0, 3000, image.shape[0] * image.shape[1])
    times = []
    for _ in range(repeats):
        began = time.thread_time()
        np.sort(values)
        cv2.cvtColor(cv2.GaussianBlur(image, (5, 5), 1.0), cv2.COLOR_RGB2LAB)
        with torch.inference_mode():
            torch.nn.functional.conv2d(batch, weight, padding=1)
        np.bincount(ids, weights=image[..., 0].ravel(), minlength=3000)
        times.append((time.thread_time() - began) * 1e3)
    return statistics.median(times)


def cpu_by_thread() -> dict[str, float]:
    """CPU seconds so far of each of this process's threads, by name (torch's unnamed pool
    threads together), and of its child processes (the KISS-ICP registration)."""
    names = {t.native_id: t.name for t in threading.enumerate()}
    process = psutil.Process()
    seconds: dict[str, float] = {}
    for thread in process.threads():
        name = names.get(thread.id, "torch pool")
        name = {"MainThread": "predictor", "odometry": "odometry thread"}.get(name, name)
        seconds[name] = seconds.get(name, 0.0) + thread.user_time + thread.system_time
    children = process.children(recursive=True)
    seconds["kiss-icp process"] = sum(sum(c.cpu_times()[:2]) for c in children)
    return seconds


def cpu_per_frame(before: dict, after: dict, reading_s: float, frames: int) -> dict:
    """CPU ms a frame between two ``cpu_by_thread`` readings, the source's reading taken
    out of the main thread's; ``total`` leaves out the trainer's (idle) thread."""
    per = {k: (after[k] - before.get(k, 0.0)) * 1e3 / frames for k in after}
    per["predictor"] -= reading_s * 1e3 / frames
    per["source reading"] = reading_s * 1e3 / frames
    per = {k: round(v, 2) for k, v in per.items()}
    per["total"] = round(sum(v for k, v in per.items()
                             if k not in ("online-trainer", "source reading")), 2)
    return per


def _median_stages(runs: list[dict]) -> dict:
    stages = runs[0]["foreground_ms"]
    return {
        stage: {q: round(statistics.median(r["foreground_ms"][stage][q] for r in runs), 1)
                for q in ("p50", "p95")}
        for stage in stages
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", default="synthetic:unpaved")
    parser.add_argument("--frames", type=int, default=250)
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--out", type=Path, default=Path("bench_results/online.json"))
    args = parser.parse_args()
    config = load_config(None, args.overrides)
    rate_hz = open_source(args.source, config).rate_hz
    runs = [one_run(args.source, args.frames, config, rate_hz, True, 0) for _ in range(args.runs)]
    first = int(statistics.median(r["first_measured_frame"] for r in runs))
    alone = [one_run(args.source, args.frames, config, rate_hz, False, first)
             for _ in range(args.runs)]
    result = {
        "source": args.source,
        "frames": args.frames,
        "adapt": config.online.adapt,
        "device": runs[0]["device"],
        "rate_hz": rate_hz,
        "runs": runs,
        "runs_without_trainer": alone,
        "latency_ms_p50": round(statistics.median(r["p50"] for r in runs), 1),
        "latency_ms_p95": round(statistics.median(r["p95"] for r in runs), 1),
        "goal_foreground_ms_p95": 1e3 / rate_hz,
        # per frame: predict, evaluate (prequential), odometry, labeling, replay insert,
        # viewer and their total, with the trainer running and with it idle
        "foreground_ms": _median_stages(runs),
        "foreground_ms_without_trainer": _median_stages(alone),
        "foreground_cpu_per_reference": statistics.median(
            r["foreground_cpu_per_reference"] for r in alone
        ),
        "foreground_cpu_ms_per_frame": {
            k: round(statistics.median(r["foreground_cpu_ms_per_frame"].get(k, 0.0)
                                       for r in alone), 2)
            for k in alone[0]["foreground_cpu_ms_per_frame"]
        },
    }
    for key in ("head_step_rate", "encoder_step_rate", "head_steps_per_s",
                "encoder_steps_per_s", "head_steps_per_frame", "encoder_steps_per_frame"):
        values = [r[key] for r in runs if r[key] is not None]
        result[key] = round(statistics.median(values), 4) if values else None
    emit(result, args.out)


if __name__ == "__main__":
    main()
