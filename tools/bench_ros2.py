"""Benchmark of the ROS 2 node live: frames it scores per second and the latency from an
image's header stamp to its score arriving back, with learning on.

Usage: python tools/bench_ros2.py [--source synthetic:unpaved] [--frames 250] [--rate 10]
       [--set key=value ...] [--out bench_results/ros2.json]

The frames are rendered first, then played as a vehicle's drivers would publish them
(``online_trav.ros2.playback``, serialised ahead) from a Zenoh peer in this process to
``online-trav ros2`` in another, on loopback, paced at ``--rate`` and stamped with the wall
clock when sent. The
score samples coming back give the latency (same host, same clock: stamp to arrival, so
CDR encoding and transport are in it); the status messages say which frames went unscored
(stale: ``online.realtime_stale_s`` late) and when the trainer had stepped. ``after_training``
holds the figures of the frames scored once the trainer had taken its first step.
"""

from __future__ import annotations

import argparse
import json
import signal
import socket
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from bench_output import emit  # tools/ is on sys.path when run as a script
from tqdm import tqdm

from online_trav.config import load_config
from online_trav.online.stats import percentiles
from online_trav.ros2.interfaces import (
    CAMERA_INFO,
    IMAGE,
    POINT_CLOUD,
    STRING,
    TF_MESSAGE,
    Interfaces,
)
from online_trav.ros2.participant import Participant
from online_trav.ros2.playback import calibration_messages, frame_messages
from online_trav.ros2.wire import SENSOR_DATA, TF_STATIC, QoS, graph_keyexpr
from online_trav.sources import open_source

DOMAIN = 42
TOPICS = {"image": "/bench/image", "points": "/bench/points", "info": "/bench/camera_info"}


STAMP_END = 12  # CDR: a 4-byte encapsulation header, then the header's stamp (int32, uint32)


def _stamp(ns: int) -> bytes:
    """The start of a little-endian CDR message whose header stamp is ``ns``."""
    sec, nanosec = divmod(ns, 10**9)
    return bytes.fromhex("00010000") + struct.pack("<iI", sec, nanosec)


def _port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait_for_node(player: Participant, proc: subprocess.Popen, timeout: float = 600) -> None:
    """Until the node's four subscriptions are in the graph."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        replies = player.session.liveliness().get(graph_keyexpr(DOMAIN), timeout=2)
        keys = [str(r.ok.key_expr) for r in replies if r.ok is not None]
        if sum("/MS/" in k and "/online_trav/" in k for k in keys) == 4:
            return
        if proc.poll() is not None:
            raise SystemExit(f"the node exited: {proc.stderr.read()}")
        time.sleep(0.2)
    raise SystemExit("the node did not come up")


def _play(player: Participant, interfaces: Interfaces, calibration, payloads: list, rate: float):
    """Calibration once, then image and scan pairs on the clock at ``rate``; returns the
    seconds the playing took."""
    tf, info = calibration_messages(interfaces, calibration, time.time_ns())
    tf_pub = player.publisher("/tf_static", TF_MESSAGE, TF_STATIC)
    info_pub = player.publisher(TOPICS["info"], CAMERA_INFO, SENSOR_DATA)
    image_pub = player.publisher(TOPICS["image"], IMAGE, SENSOR_DATA)
    cloud_pub = player.publisher(TOPICS["points"], POINT_CLOUD, SENSOR_DATA)
    tf_pub.put(interfaces.serialize(tf, TF_MESSAGE))
    info_pub.put(interfaces.serialize(info, CAMERA_INFO))
    time.sleep(0.5)
    start = time.monotonic()
    for k, (image, cloud) in enumerate(tqdm(payloads, desc="play")):
        time.sleep(max(0.0, start + k / rate - time.monotonic()))
        stamp = _stamp(time.time_ns())
        image_pub.put(stamp + image)
        cloud_pub.put(stamp + cloud)
        if k % 10 == 0:  # CameraInfo comes with the camera, as drivers send it
            info_pub.put(interfaces.serialize(info, CAMERA_INFO))
    return time.monotonic() - start


def _latencies(interfaces: Interfaces, scores: list, status: list[dict]) -> tuple[list, list]:
    """Stamp-to-score milliseconds of every score received, and of those scored once the
    trainer had stepped."""
    trained = {s["frame"] for s in status if (s["trainer_head_steps"] or 0) > 0}
    latency = []
    for arrival_ns, payload in scores:
        stamp = interfaces.deserialize(payload, IMAGE).header.stamp
        latency.append((arrival_ns - stamp.sec * 10**9 - stamp.nanosec) / 1e6)
    scored_frames = [s["frame"] for s in status if s["scored"]]
    after = [ms for ms, f in zip(latency, scored_frames, strict=False) if f in trained]
    return latency, after


def _arguments() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--source", default="synthetic:unpaved")
    parser.add_argument("--frames", type=int, default=250)
    parser.add_argument("--rate", type=float, default=10.0, help="images (and scans) per second")
    parser.add_argument("--set", dest="sets", action="append", default=[])
    parser.add_argument("--out", type=Path)
    return parser.parse_args()


def main() -> None:
    args = _arguments()
    config = load_config(None, args.sets)
    interfaces = Interfaces(config.ros2.distro)
    frames = list(tqdm(open_source(args.source, config, stop=args.frames), desc="render"))
    payloads = [  # serialised ahead, so that playing costs this process next to nothing
        (interfaces.serialize(image, IMAGE)[STAMP_END:],
         interfaces.serialize(cloud, POINT_CLOUD)[STAMP_END:])
        for image, cloud in (frame_messages(interfaces, f, 0) for f in frames)
    ]
    port = _port()
    player = Participant(
        "bench_player", interfaces, DOMAIN, connect=[], listen=[f"tcp/127.0.0.1:{port}"]
    )
    scores, statuses = [], []
    player.subscribe("/online_trav/score", IMAGE, SENSOR_DATA, lambda s: scores.append(
        (time.time_ns(), s.payload)))
    player.subscribe("/online_trav/status", STRING, QoS(), statuses.append)
    with tempfile.TemporaryDirectory(prefix="bench-ros2-") as run:
        node = [sys.executable, "-m", "online_trav.cli", "ros2", "--image", TOPICS["image"],
                "--points", TOPICS["points"], "--camera-info", TOPICS["info"],
                "--domain-id", str(DOMAIN), "--connect", f"tcp/127.0.0.1:{port}",
                "--out", str(Path(run) / "node")]
        node += [word for s in args.sets for word in ("--set", s)]
        proc = subprocess.Popen(node, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            _wait_for_node(player, proc)
            played_s = _play(player, interfaces, frames[0].calibration, payloads, args.rate)
            time.sleep(3.0)
            proc.send_signal(signal.SIGINT)
            proc.communicate(timeout=600)
            summary = json.loads((Path(run) / "node" / "summary.json").read_text())
        finally:
            if proc.poll() is None:
                proc.kill()
            player.close()
    status = [json.loads(interfaces.deserialize(s.payload, STRING).data) for s in statuses]
    latency, after = _latencies(interfaces, scores, status)
    emit(
        {
            "source": args.source,
            "rate_hz": args.rate,
            "frames_sent": len(frames),
            "played_s": round(played_s, 2),
            "scores_received": len(scores),
            "scored_per_s": round(len(scores) / played_s, 2),
            "unscored_stale": sum(not s["scored"] for s in status),
            "stamp_to_score_ms": percentiles(np.array(latency)) if latency else None,
            "after_training": {
                "frames": len(after),
                "stamp_to_score_ms": percentiles(np.array(after)) if after else None,
            },
            "node": {k: summary.get(k) for k in (
                "frames", "head_steps", "encoder_steps", "latency_ms", "foreground_ms",
                "skipped_predictions", "skipped_prediction_frames", "training_start", "ros2",
            )},
            "sets": args.sets,
        },
        args.out,
    )


if __name__ == "__main__":
    main()
