"""Soak test: stream many synthetic frames through a learning session and report resident
memory along the way (goal: growth from frame 500 to frame 2000 within 200 MB).

Usage: python tools/soak_stream.py [--source synthetic:unpaved] [--frames 2000]
       [--marks 500 2000] [--set key=value ...] [--out bench_results/soak.json]
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import psutil
from bench_output import emit  # tools/ is on sys.path when run as a script
from tqdm import tqdm

from online_trav.config import load_config
from online_trav.online.session import Session
from online_trav.sources import open_source

MB = 2**20


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", default="synthetic:unpaved")
    parser.add_argument("--frames", type=int, default=2000)
    parser.add_argument("--marks", type=int, nargs="+", default=[500, 2000])
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--goal-mb", type=float, default=200.0)
    parser.add_argument("--out", type=Path, default=Path("bench_results/soak.json"))
    args = parser.parse_args()
    config = load_config(None, args.overrides)
    process = psutil.Process()
    rss: dict[str, float] = {}
    started = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="soak-") as run:
        session = Session(config, Path(run))
        source = open_source(args.source, config, stop=args.frames)
        for n, frame in enumerate(tqdm(source, total=len(source), desc="soak", unit="frame"), 1):
            session.push(frame)
            if n in args.marks:
                rss[str(n)] = round(process.memory_info().rss / MB, 1)
        summary = session.close()
    first, last = rss[str(args.marks[0])], rss[str(args.marks[-1])]
    result = {
        "source": args.source,
        "frames": summary["frames"],
        "rss_mb": rss,
        "growth_mb": round(last - first, 1),
        "goal_growth_mb": args.goal_mb,
        "within_goal": last - first <= args.goal_mb,
        "trainer_steps": summary["trainer_steps"],
        "replay_frames": summary["replay_frames"],
        "wall_s": round(time.perf_counter() - started, 1),
    }
    emit(result, args.out)


if __name__ == "__main__":
    main()
