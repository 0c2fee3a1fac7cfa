"""ROS 1 and ROS 2 bags through ``rosbags``: how users bring their own vehicle's data.

Spec: ``rosbag:BAG?image=TOPIC&points=TOPIC[&info=TOPIC]``. Each image is paired with the
scan nearest in bag time within ``sources.rosbag.pair_tolerance_s``; frame times are the
image header stamps. The camera matrix comes from CameraInfo (or ``sources.rosbag.K``), the
extrinsic from ``/tf_static`` between the image's and the cloud's header frames (the image
frame is taken to be the optical frame, z forward) or from ``sources.rosbag.T_cam_lidar``.
Frames are read in one forward pass through the bag.
"""

from __future__ import annotations

import bisect
from collections.abc import Iterator
from pathlib import Path

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError

from online_trav.config import Config, RosbagConfig
from online_trav.frames import Calibration, Frame
from online_trav.sources.base import FrameError, Selection, Source, SourceError, expanded
from online_trav.sources.ros_messages import (
    camera_matrix,
    decode_image,
    frame_from_messages,
    stamp_seconds,
    static_transforms,
    transform_between,
)

IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CLOUD_TYPE = "sensor_msgs/msg/PointCloud2"
INFO_TYPE = "sensor_msgs/msg/CameraInfo"


def _connections(reader: AnyReader, topic: str, bag: Path, types: tuple[str, ...]):
    found = [c for c in reader.connections if c.topic == topic]
    if not found:
        topics = ", ".join(sorted({c.topic for c in reader.connections}))
        raise SourceError(f"rosbag:{bag}: no topic {topic!r} (topics: {topics})")
    if found[0].msgtype not in types:
        raise SourceError(f"rosbag:{bag}: {topic} is {found[0].msgtype}, expected {types}")
    return found


class RosbagSource(Source):
    def __init__(
        self, bag: Path, topics: dict[str, str], settings: RosbagConfig, selection: Selection
    ) -> None:
        super().__init__(selection)
        self.bag = bag
        self.settings = settings
        self.topics = topics
        self.has_lidar = "points" in topics
        reader = AnyReader([bag])
        try:
            reader.open()
        except (AnyReaderError, UnicodeDecodeError, FileNotFoundError) as exc:
            # an empty, random or foreign file; a bag folder without metadata.yaml
            why = str(exc).splitlines()[0]
            raise SourceError(f"rosbag:{bag}: not a readable ROS 1 or ROS 2 bag ({why})") from None
        try:
            self._index(reader)
            self._calibration = self._read_calibration(reader)
        finally:
            reader.close()

    def _index(self, reader: AnyReader) -> None:
        """Bag times of images and scans and the pairing between them (no decoding)."""
        images = _connections(reader, self.topics["image"], self.bag, IMAGE_TYPES)
        self.image_type = images[0].msgtype
        self.image_times = [t for _, t, _ in reader.messages(connections=images)]
        if not self.image_times:
            raise SourceError(f"rosbag:{self.bag}: topic {self.topics['image']} has no messages")
        self.pairs: list[int | None] = [None] * len(self.image_times)
        if self.has_lidar:
            clouds = _connections(reader, self.topics["points"], self.bag, (CLOUD_TYPE,))
            scan_times = [t for _, t, _ in reader.messages(connections=clouds)]
            tolerance = int(self.settings.pair_tolerance_s * 1e9)
            for i, t in enumerate(self.image_times):
                j = bisect.bisect_left(scan_times, t)
                near = [k for k in (j - 1, j) if 0 <= k < len(scan_times)]
                best = min(near, key=lambda k: abs(scan_times[k] - t), default=None)
                if best is not None and abs(scan_times[best] - t) <= tolerance:
                    self.pairs[i] = best
        duration = (self.image_times[-1] - self.image_times[0]) * 1e-9
        self.rate_hz = (len(self.image_times) - 1) / duration if duration > 0 else 10.0

    def _first(self, reader: AnyReader, topic: str, types: tuple[str, ...]):
        conns = _connections(reader, topic, self.bag, types)
        for conn, _, raw in reader.messages(connections=conns):
            return reader.deserialize(raw, conn.msgtype)
        raise SourceError(f"rosbag:{self.bag}: topic {topic} has no messages")

    def _read_calibration(self, reader: AnyReader) -> Calibration:
        image = self._first(reader, self.topics["image"], IMAGE_TYPES)
        if "info" in self.topics:
            info = self._first(reader, self.topics["info"], (INFO_TYPE,))
            K, size = camera_matrix(info)
        elif self.settings.K is not None:
            K = np.array(self.settings.K)
            size = decode_image(image, self.image_type).shape[:2]
        else:
            raise SourceError(f"rosbag:{self.bag}: give &info=TOPIC or sources.rosbag.K")
        self.t0 = stamp_seconds(image.header)
        T_cam_lidar = self._extrinsic(reader, image)
        try:
            return Calibration(K=K, T_cam_lidar=T_cam_lidar, image_size=size)
        except ValueError as exc:
            raise SourceError(f"rosbag:{self.bag}: calibration: {exc}") from None

    def _extrinsic(self, reader: AnyReader, image) -> np.ndarray:
        if self.settings.T_cam_lidar is not None:
            return np.array(self.settings.T_cam_lidar)
        if not self.has_lidar:
            return np.eye(4)
        cloud = self._first(reader, self.topics["points"], (CLOUD_TYPE,))
        camera_frame = self.settings.camera_frame or image.header.frame_id.lstrip("/")
        lidar_frame = self.settings.lidar_frame or cloud.header.frame_id.lstrip("/")
        tree: dict = {}
        tf_conns = [c for c in reader.connections if c.topic == "/tf_static"]
        for conn, _, raw in reader.messages(connections=tf_conns):
            tree.update(static_transforms(reader.deserialize(raw, conn.msgtype)))
        try:
            return transform_between(tree, camera_frame, lidar_frame)
        except KeyError as exc:
            raise SourceError(
                f"rosbag:{self.bag}: {exc.args[0]}; give sources.rosbag.T_cam_lidar instead"
            ) from None

    def raw_length(self) -> int:
        return len(self.image_times)

    def read(self, index: int) -> Frame:
        frame = next(self.records([index]))[1]
        if isinstance(frame, FrameError):
            raise frame
        return frame

    def records(self, indices) -> Iterator[tuple[int, Frame | FrameError]]:
        """The wanted frames in one forward pass through the bag.

        Pairs are monotonic in time, so a scan older than the next wanted frame's pair is
        dropped: memory holds only the few messages that wait for their partner.
        """
        wanted = sorted(set(indices))
        if not wanted:
            return
        wanted_set = set(wanted)
        needed_scans = {self.pairs[i] for i in wanted if self.pairs[i] is not None}
        image_topic = self.topics["image"]
        images: dict[int, tuple] = {}
        scans: dict[int, tuple] = {}
        seen = {topic: -1 for topic in self.topics.values()}
        position = 0
        with AnyReader([self.bag]) as reader:
            topics = {image_topic, self.topics.get("points")}
            conns = [c for c in reader.connections if c.topic in topics]
            for conn, _, raw in reader.messages(connections=conns):
                seen[conn.topic] += 1
                n = seen[conn.topic]
                if conn.topic == image_topic and n in wanted_set:
                    images[n] = (conn.msgtype, reader.deserialize(raw, conn.msgtype))
                elif conn.topic != image_topic and n in needed_scans:
                    scans[n] = (conn.msgtype, reader.deserialize(raw, conn.msgtype))
                while position < len(wanted) and wanted[position] in images:
                    index = wanted[position]
                    pair = self.pairs[index]
                    if pair is not None and pair not in scans:
                        break
                    yield index, self._frame(index, images.pop(index), scans.get(pair))
                    position += 1
                    if position == len(wanted):
                        return
                    upcoming = self.pairs[wanted[position]]
                    if upcoming is not None:
                        for k in [k for k in scans if k < upcoming]:
                            del scans[k]

    def _frame(self, index: int, image_msg: tuple, scan_msg: tuple | None) -> Frame | FrameError:
        msgtype, msg = image_msg
        return frame_from_messages(
            index,
            stamp_seconds(msg.header) - self.t0,
            msg,
            msgtype,
            None if scan_msg is None else scan_msg[1],
            self._calibration,
            str(self.bag),
            f"rosbag:{self.bag} {self.topics['image']} message {index}",
        )


def open_rosbag(target: str, params: dict, config: Config, selection: Selection) -> RosbagSource:
    bag = expanded("rosbag", target)
    if not bag.exists():
        raise SourceError(f"rosbag:{target}: bag does not exist")
    if "image" not in params:
        raise SourceError(f"rosbag:{target}: give the image topic as ?image=TOPIC")
    topics = {k: params[k] for k in ("image", "points", "info") if params.get(k)}
    return RosbagSource(bag, topics, config.sources.rosbag, selection)
