"""The ROS 2 node end to end, with no ROS installed: a Zenoh peer in this test plays a bag
written with rosbags exactly as rmw_zenoh puts messages on the wire (data keys with the type
hash, CDR payloads, attachments, liveliness tokens), to ``online-trav ros2`` on loopback;
its scores equal those of the ``rosbag:`` stream of the same bag, one per image, under the
image's header, for raw and compressed images; /tf_static, published before the node
starts, reaches it from the publisher's cache (transient local); SIGINT ends it with the
final checkpoint and summary."""

from __future__ import annotations

import json
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rosbags.rosbag2 import Writer
from test_online import TINY, tiny

from online_trav.online.session import Session
from online_trav.ros2.interfaces import (
    CAMERA_INFO,
    COMPRESSED_IMAGE,
    IMAGE,
    OCCUPANCY_GRID,
    ODOMETRY,
    POINT_CLOUD,
    STRING,
    TF_MESSAGE,
    Interfaces,
)
from online_trav.ros2.playback import calibration_messages, frame_messages
from online_trav.ros2.wire import (
    SENSOR_DATA,
    TF_STATIC,
    QoS,
    dds_type_name,
    entity_gid,
    graph_keyexpr,
)
from online_trav.sources import open_source

pytest.importorskip("zenoh")
pytest.importorskip("xxhash")
from online_trav.ros2.participant import Participant  # noqa: E402

FRAMES, DOMAIN = 12, 7
TOPICS = {"image": "/camera/image", "points": "/lidar/points", "info": "/camera/camera_info"}
T0_NS = 1_700_000_000 * 10**9
# reproducible whatever the load: steps in lockstep, no frame stale, pairs by stamp alone
SETS = [*TINY, "online.lockstep=1", "online.realtime_stale_s=600", "ros2.pair_wait_s=600"]


def _bag_messages(interfaces: Interfaces, frames, compressed: bool):
    """(topic, msgtype, bag time ns, message) of the synthetic frames, in bag order; a scan
    is stamped as its image and comes 5 ms after it."""
    tf, info = calibration_messages(interfaces, frames[0].calibration, T0_NS)
    msgs = [("/tf_static", TF_MESSAGE, T0_NS, tf), (TOPICS["info"], CAMERA_INFO, T0_NS, info)]
    for frame in frames:
        ns = T0_NS + round(frame.time * 1e9)
        image, cloud = frame_messages(interfaces, frame, ns, compressed)
        msgs.append((_image_topic(compressed), image.__msgtype__, ns, image))
        msgs.append((TOPICS["points"], POINT_CLOUD, ns + 5_000_000, cloud))
    return sorted(msgs, key=lambda m: m[2])


def _image_topic(compressed: bool) -> str:
    return TOPICS["image"] + ("/compressed" if compressed else "")


def _write_bag(
    path: Path, interfaces: Interfaces, compressed: bool
) -> list[tuple[str, str, bytes]]:
    """A ROS 2 bag of synthetic frames; returns its (topic, type, CDR) in bag order."""
    frames = list(open_source("synthetic:unpaved", tiny(), stop=FRAMES))
    ts = interfaces.store
    played = []
    with Writer(path, version=9) as writer:
        conns = {}
        for topic, msgtype, ns, msg in _bag_messages(interfaces, frames, compressed):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=ts)
            data = interfaces.serialize(msg, msgtype)
            writer.write(conns[topic], ns, data)
            played.append((topic, msgtype, data))
    return played


def _reference_scores(bag: Path, run: Path, image_topic: str) -> list[np.ndarray]:
    """What ``stream rosbag:`` scores on the bag (its loop: warm up, then push each frame)."""
    spec = f"rosbag:{bag}?image={image_topic}&points={TOPICS['points']}&info={TOPICS['info']}"
    config = tiny("online.lockstep=1")
    session = Session(config, run)
    scores = []
    for frame in open_source(spec, config):
        if session.stats.first_push is None:
            session.warm_up(frame)
        scores.append(session.push(frame).score)
    session.close()
    return scores


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _wait(condition, timeout: float, what: str, proc: subprocess.Popen):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        value = condition()
        if value:
            return value
        if proc.poll() is not None:
            pytest.fail(f"the node exited ({proc.returncode}) while waiting for {what}:"
                        f" {proc.stderr.read()}")
        time.sleep(0.1)
    pytest.fail(f"timed out waiting for {what}")


@pytest.mark.parametrize("compressed", [False, True], ids=["raw", "compressed"])
def test_node_scores_a_bag_played_over_zenoh_as_the_rosbag_stream_does(tmp_path, compressed):
    interfaces = Interfaces("jazzy")
    bag, image_topic = tmp_path / "drive", _image_topic(compressed)
    played = _write_bag(bag, interfaces, compressed)
    reference = _reference_scores(bag, tmp_path / "reference", image_topic)
    port = _free_port()
    player = Participant("bag_player", interfaces, DOMAIN, connect=[],
                         listen=[f"tcp/127.0.0.1:{port}"])
    publishers = {"/tf_static": player.publisher("/tf_static", TF_MESSAGE, TF_STATIC)}
    publishers["/tf_static"].put(played[0][2])  # before the node exists: it asks the cache
    run = tmp_path / "node"
    args = ["ros2", "--image", image_topic, "--points", TOPICS["points"],
            "--camera-info", TOPICS["info"], "--domain-id", str(DOMAIN),
            "--connect", f"tcp/127.0.0.1:{port}", "--out", str(run)]
    for s in SETS:
        args += ["--set", s]
    proc = subprocess.Popen([sys.executable, "-m", "online_trav.cli", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        scores, statuses, odoms, tfs, grids = [], [], [], [], []
        player.subscribe("/online_trav/score", IMAGE, SENSOR_DATA, scores.append)
        player.subscribe("/online_trav/status", STRING, QoS(), statuses.append)
        player.subscribe("/online_trav/odom", ODOMETRY, QoS(), odoms.append)
        player.subscribe("/tf", TF_MESSAGE, QoS(), tfs.append)
        player.subscribe("/online_trav/grid", OCCUPANCY_GRID, QoS(), grids.append)

        def node_tokens():  # the node, its 4 subscriptions and 6 publishers
            replies = player.session.liveliness().get(graph_keyexpr(DOMAIN), timeout=2)
            keys = [str(r.ok.key_expr) for r in replies if r.ok is not None]
            mine = [k for k in keys if "/online_trav" in k]
            return mine if len(mine) == 11 else None

        tokens = _wait(node_tokens, 120, "the node's liveliness tokens", proc)
        zid = tokens[0].split("/")[2]
        prefix = f"@ros2_lv/{DOMAIN}/{zid}/0"
        hashed = {t: interfaces.type_hash(t) for t in (IMAGE, POINT_CLOUD, STRING)}
        assert f"{prefix}/0/NN/%/%/online_trav" in tokens  # `ros2 node list` sees /online_trav
        image_type = COMPRESSED_IMAGE if compressed else IMAGE
        image_sub = (f"MS/%/%/online_trav/{image_topic.replace('/', '%')}/"
                     f"{dds_type_name(image_type)}/{interfaces.type_hash(image_type)}/"
                     "2::,5:,:,:,,")
        assert any(t.endswith(image_sub) for t in tokens), tokens
        score_pub = next(t for t in tokens if "/MP/" in t and "%online_trav%score/" in t)
        assert score_pub.endswith(f"/sensor_msgs::msg::dds_::Image_/{hashed[IMAGE]}/2::,5:,:,:,,")

        for topic, msgtype, _ in played:
            if topic not in publishers:
                publishers[topic] = player.publisher(topic, msgtype, SENSOR_DATA)
        for topic, _, data in played[1:]:  # /tf_static went first
            publishers[topic].put(data)
            time.sleep(0.02)
        _wait(lambda: len(scores) >= FRAMES, 240, f"{FRAMES} scores", proc)
        # the grids come after bookkeeping, which lags behind the scores on a loaded machine
        _wait(lambda: len(grids) >= FRAMES, 240, f"{FRAMES} grids", proc)
        time.sleep(0.5)  # nothing more should come
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
        player.close()
    assert proc.returncode == 0, err
    assert len(scores) == FRAMES  # one output per input image
    images = [interfaces.deserialize(d, ty) for t, ty, d in played if t == image_topic]
    gid = entity_gid(score_pub)
    for k, (sample, image, expected) in enumerate(zip(scores, images, reference, strict=True)):
        msg = interfaces.deserialize(sample.payload, IMAGE)
        assert msg.header.stamp == image.header.stamp and msg.header.frame_id == "camera"
        assert (msg.encoding, msg.height, msg.width) == ("32FC1", *expected.shape)
        score = np.frombuffer(msg.data.tobytes(), "<f4").reshape(msg.height, msg.width)
        np.testing.assert_allclose(score, expected, atol=1e-5)
        assert sample.attachment.sequence_number == k + 1 and sample.attachment.gid == gid
    assert json.loads(interfaces.deserialize(statuses[-1].payload, STRING).data)["frames"] == FRAMES
    summary = json.loads((run / "summary.json").read_text())
    assert summary["frames"] == FRAMES and summary["interrupted"] == "SIGINT"
    assert summary["ros2"]["published_scores"] == FRAMES and summary["head_steps"] > 0
    assert summary["ros2"]["unpaired_images"] == 0 and summary["ros2"]["bad_messages"] == 0
    assert (run / "online_checkpoint.pt").exists()
    # a planner's inputs: the odometry, its transform and the grid of every frame, each
    # stamped as its image, in the odometry frame
    assert len(odoms) == len(tfs) == len(grids) == FRAMES
    odom = [interfaces.deserialize(s.payload, ODOMETRY) for s in odoms]
    assert [o.header.stamp for o in odom] == [i.header.stamp for i in images]
    assert {o.header.frame_id for o in odom} == {"odom"} and odom[0].child_frame_id == "lidar"
    last = odom[-1].pose.pose.position
    np.testing.assert_allclose([last.x, last.y, last.z], summary["final_position_m"], atol=1e-2)
    tf = interfaces.deserialize(tfs[-1].payload, TF_MESSAGE).transforms[0]
    assert (tf.header.frame_id, tf.child_frame_id) == ("odom", "lidar")
    assert tf.transform.translation.x == last.x
    grid = interfaces.deserialize(grids[-1].payload, OCCUPANCY_GRID)
    cells = round(summary["grid"]["extent_m"] / summary["grid"]["cell_m"])
    assert (grid.info.width, grid.info.height) == (cells, cells)
    assert grid.header.frame_id == "odom" and grid.info.resolution == pytest.approx(0.2)
    known = grid.data[grid.data >= 0]
    assert len(known) == summary["grid"]["known_cells"] and (known <= 100).all()
    assert json.loads(out)["frames"] == FRAMES  # the summary is printed, as stream prints it
