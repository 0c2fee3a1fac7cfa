"""Kill test: a lockstep stream SIGKILLed at random moments and resumed each
time to the end, against the same stream run once without a stop.

Checks that the replay memory holds every labeled frame once, that summary.json's
prequential figures cover every frame of the run, and how far the final tail figures
(last ``online.eval_tail`` frames) lie from the uninterrupted run's (goal: within 0.02).
Kill moments are drawn uniformly over 5 to 90 % of the wall time an uninterrupted run took,
scaled by the share of frames not yet stored, so that resumed sessions, which are shorter,
are killed too; some fall before the first checkpoint, some during replay inserts and
checkpoint writes.

``--noise-seeds N`` also streams the uninterrupted run with ``online.seed`` 1..N and
reports how far their tails lie from the reference (``seed_spread``): the learner's own
run-to-run spread, against which a gap is read (the pass rule stays the 0.02 goal).

Usage: python tools/kill_test.py [--source synthetic:unpaved] [--frames 300] [--kills 5]
       [--seed 0] [--noise-seeds 0] [--set key=value ...] [--work DIR]
       [--out bench_results/kill.json]
"""

from __future__ import annotations

import argparse
import json
import random
import subprocess
import sys
import time
from pathlib import Path

from bench_output import emit  # tools/ is on sys.path when run as a script
from tqdm import tqdm

from replay import ReplayMemory

FIGURES = ("auroc", "maxf", "ap", "within_row_auroc")


def stream(args: argparse.Namespace, run: Path, resume: bool) -> list[str]:
    where = ["--resume", str(run)] if resume else ["--out", str(run)]
    sets = [a for s in args.overrides for a in ("--set", s)]
    return [
        sys.executable, "-m", "online_trav.cli", "stream", args.source, "--stop",
        str(args.frames), "--lockstep", str(args.lockstep), *where, *sets,
    ]


def stored_frames(run: Path) -> int:
    if not (run / "replay.db").is_file():
        return 0
    with ReplayMemory(run / "replay.db") as memory:
        return len(memory)


def tails(summary: dict) -> dict[str, dict]:
    return {
        s["condition"]: {k: s["tail"].get(k) for k in FIGURES}
        for s in summary["prequential"]["segments"]
    }


def tail_gaps(ours: dict, theirs: dict) -> dict[str, dict]:
    """Per condition and figure, how far one run's tail lies from another's."""
    return {
        c: {k: round(abs(ours[c][k] - theirs[c][k]), 4) for k in FIGURES if ours[c][k] is not None}
        for c in theirs
        if c in ours
    }


def seed_spread(args: argparse.Namespace, expected: dict) -> dict[str, dict]:
    """The largest tail gap, per figure, of uninterrupted runs with other online seeds."""
    spread: dict[str, dict] = {}
    for seed in tqdm(range(1, args.noise_seeds + 1), desc="seed spread", unit="run"):
        run = args.work / f"seed{seed}"
        seeded = argparse.Namespace(**{**vars(args), "overrides": [*args.overrides,
                                                                  f"online.seed={seed}"]})
        subprocess.run(stream(seeded, run, False), check=True, capture_output=True)
        gaps = tail_gaps(tails(json.loads((run / "summary.json").read_text())), tails(expected))
        for condition, figures in gaps.items():
            worst = spread.setdefault(condition, {})
            for k, v in figures.items():
                worst[k] = max(worst.get(k, 0.0), v)
    return spread


def kill_and_resume(
    args: argparse.Namespace, run: Path, whole_s: float, rng: random.Random, quiet: dict
) -> list[dict]:
    """Stream into ``run`` and kill it ``--kills`` times at random moments (over what is left
    of the run), resuming after each; the last resume runs to the end. Returns the kills."""
    kills = []
    for n in tqdm(range(args.kills + 1), desc="kill test", unit="session"):
        proc = subprocess.Popen(stream(args, run, n > 0), **quiet)
        if n == args.kills:
            if proc.wait() != 0:
                sys.exit(f"error: the last resume exited {proc.returncode}")
            break
        # over what is left of the run: a resumed session streams from its last stored label
        left = 1.0 - stored_frames(run) / args.frames
        at = rng.uniform(0.05, 0.9) * whole_s * max(left, 0.2)
        try:
            proc.wait(timeout=at)
            kills.append({"after_s": round(at, 1), "killed": False})  # it ended first
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
            kills.append({"after_s": round(at, 1), "killed": True})
    return kills


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--source", default="synthetic:unpaved")
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--kills", type=int, default=5)
    parser.add_argument("--lockstep", type=int, default=1)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--noise-seeds", type=int, default=0)
    parser.add_argument("--set", dest="overrides", action="append", default=[])
    parser.add_argument("--work", type=Path, default=Path("runs/kill-test"))
    parser.add_argument("--out", type=Path, default=Path("bench_results/kill.json"))
    args = parser.parse_args()
    if args.work.exists():
        sys.exit(f"error: --work {args.work} exists; remove it or give another folder")
    rng = random.Random(args.seed)
    reference = args.work / "reference"
    started = time.monotonic()
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    subprocess.run(stream(args, reference, False), check=True, **quiet)
    whole_s = time.monotonic() - started
    expected = json.loads((reference / "summary.json").read_text())

    run = args.work / "killed"
    kills = kill_and_resume(args, run, whole_s, rng, quiet)
    summary = json.loads((run / "summary.json").read_text())
    with ReplayMemory(run / "replay.db") as memory:
        keys = [(i.sequence, i.frame_index) for i in map(memory.get, memory.ids())]
    with ReplayMemory(reference / "replay.db") as memory:
        reference_frames = len(memory)
    counted = sum(s["frames"] for s in summary["prequential"]["segments"])
    ours, theirs = tails(summary), tails(expected)
    gaps = tail_gaps(ours, theirs)
    worst = max((g for c in gaps.values() for g in c.values()), default=None)
    result = {
        "source": args.source,
        "frames": args.frames,
        "uninterrupted_s": round(whole_s, 1),
        "kills": kills,
        "replay_frames": len(keys),
        "replay_unique": len(set(keys)),
        "reference_replay_frames": reference_frames,
        "prequential_frames": counted,
        "tail": ours,
        "reference_tail": theirs,
        "tail_gap": gaps,
        "worst_tail_gap": worst,
        "seed_spread": seed_spread(args, expected) if args.noise_seeds else None,
        "pass": len(keys) == len(set(keys)) == reference_frames
        and counted == args.frames
        and worst is not None
        and worst <= 0.02,
    }
    emit(result, args.out)


if __name__ == "__main__":
    main()
