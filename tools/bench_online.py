"""Benchmark of online learning: foreground latency (frame in to score out) while the
background trainer runs, and the trainer's steps per second, on a synthetic stream.

Usage: python tools/bench_online.py [--source synthetic:unpaved] [--frames 250] [--runs 3]
       [--set key=value ...] [--out bench_results/online.json]

Frames are pushed at the sensor rate (as on a vehicle), so the trainer has the time between
frames; latency percentiles and steps/s are medians over runs. The steps/s figure divided by
the frame rate (``trainer_steps_per_frame``) is this machine's real-time pace; ``--lockstep N``
takes whole steps per frame, so below 1 step per frame lockstep runs ahead of this machine.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
from pathlib import Path

import numpy as np
from bench_output import emit  # tools/ is on sys.path when run as a script
from tqdm import tqdm

from online_trav.config import load_config
from online_trav.pacing import RealtimePacer
from online_trav.session import Session
from online_trav.sources import open_source


def one_run(source: str, frames: int, config) -> dict:
    with tempfile.TemporaryDirectory(prefix="bench-online-") as run:
        session = Session(config, Path(run))
        pacer = RealtimePacer(stale_after_s=float("inf"))
        latencies = []
        src = open_source(source, config, stop=frames)
        for frame in tqdm(src, total=len(src), desc="bench", unit="frame", leave=False):
            pacer.wait(frame.time)
            prediction = session.push(frame)
            # only while the trainer runs: from about frame 110, once the first labels
            # exist (hence 250 frames by default, about 140 measured per run)
            if session.trainer.steps > 0:
                latencies.append(prediction.latency_ms)
        summary = session.close()
    lat = np.array(latencies)
    return {
        "p50": float(np.percentile(lat, 50)),
        "p95": float(np.percentile(lat, 95)),
        "steps_per_s": summary["trainer_steps_per_s"],
        "trainer_steps": summary["trainer_steps"],
        "measured_frames": len(lat),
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
    runs = [one_run(args.source, args.frames, config) for _ in range(args.runs)]
    rate = open_source(args.source, config).rate_hz
    steps = statistics.median(r["steps_per_s"] for r in runs)
    result = {
        "source": args.source,
        "frames": args.frames,
        "runs": runs,
        "latency_ms_p50": round(statistics.median(r["p50"] for r in runs), 1),
        "latency_ms_p95": round(statistics.median(r["p95"] for r in runs), 1),
        "goal_latency_ms_p95": 150.0,
        "trainer_steps_per_s": round(steps, 3),
        "trainer_steps_per_frame": round(steps / rate, 4),
    }
    emit(result, args.out)


if __name__ == "__main__":
    main()
