"""The traversability node: camera and LiDAR in over rmw_zenoh's wire format, the same
``Session`` as ``stream --realtime``, score, mask and status out under the image's header.

Zenoh's callback threads only queue the raw samples (``ros2.inbox``); the node's own loop
decodes them, pairs each image with the scan nearest in stamp, builds the frame as the
``rosbag:`` source does (camera matrix from CameraInfo or ``sources.rosbag.K``, extrinsic
from ``/tf_static`` or ``sources.rosbag.T_cam_lidar``) and pushes it. A frame that waited
longer than ``online.realtime_stale_s`` since it arrived is labeled but not scored, as in
``stream --realtime``.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass, field

import numpy as np

from online_trav.config import Config
from online_trav.frames import Calibration
from online_trav.online.records import InFlight
from online_trav.online.session import Session
from online_trav.online.stats import percentiles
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
from online_trav.ros2.messages import (
    mask_image,
    occupancy_grid,
    odometry,
    score_image,
    status_message,
    tf_message,
)
from online_trav.ros2.pairing import Stamped, StampPairer
from online_trav.ros2.participant import Participant, Received
from online_trav.ros2.wire import SENSOR_DATA, TF_STATIC, QoS, ros_type_name
from online_trav.sources.base import FrameError, SourceError
from online_trav.sources.ros_messages import (
    camera_matrix,
    decode_image,
    frame_from_messages,
    stamp_seconds,
    static_transforms,
    transform_between,
)

log = logging.getLogger(__name__)
RELIABLE = QoS("reliable", "volatile", 10)


@dataclass
class NodeStats:
    received: dict[str, int] = field(default_factory=dict)
    dropped_inbox: int = 0
    bad_messages: int = 0
    before_calibration: int = 0
    published: int = 0
    stamp_to_score_ms: list[float] = field(default_factory=list)
    """Per published score: wall clock at publication minus the image's header stamp."""

    def summary(self, unpaired: int) -> dict:
        lat = self.stamp_to_score_ms
        return {
            "received": dict(self.received),
            "dropped_inbox": self.dropped_inbox,
            "bad_messages": self.bad_messages,
            "before_calibration": self.before_calibration,
            "unpaired_images": unpaired,
            "published_scores": self.published,
            "stamp_to_score_ms": percentiles(lat) if lat else None,
        }


class TraversabilityNode:
    """Subscriptions, publishers and the loop that feeds a session from them."""

    def __init__(
        self,
        config: Config,
        image_topic: str,
        points_topic: str,
        info_topic: str | None = None,
        domain_id: int = 0,
        connect: list[str] | None = None,
    ) -> None:
        settings = config.ros2
        rosbag = config.sources.rosbag
        if info_topic is None and rosbag.K is None:
            raise SourceError("ros2: give --camera-info TOPIC or sources.rosbag.K")
        self.config = config
        self.interfaces = Interfaces(settings.distro)
        self.participant = Participant(
            settings.node_name,
            self.interfaces,
            domain_id,
            settings.namespace,
            connect or settings.connect,
            settings.listen,
        )
        self.stats = NodeStats()
        self.pairer = StampPairer(rosbag.pair_tolerance_s, settings.pair_wait_s)
        self._inbox: queue.Queue = queue.Queue(settings.inbox)
        self._stop = threading.Event()
        self._info = None
        self._tree: dict = {}
        self._calibration: Calibration | None = None
        self._waiting_logged = False
        self._t0: float | None = None
        self._images = 0  # images taken from the pairer: the frame index
        self._pushed = 0
        self._sequence = time.strftime("ros2-%Y%m%dT%H%M%S")  # a resumed run's frames apart
        self._stamps: dict[int, tuple] = {}  # frame index: (image stamp, scan frame id)
        self._map = None  # the session's grid, from ``run``
        self._declare_topics(image_topic, points_topic, info_topic)

    def _declare_topics(self, image_topic: str, points_topic: str, info_topic: str | None) -> None:
        """The inputs to subscribe to when the loop starts, the three publishers, and every
        topic's full name (``topics``) for the status and the summary."""
        settings, rosbag = self.config.ros2, self.config.sources.rosbag
        qos = SENSOR_DATA if settings.sensor_qos == "sensor_data" else RELIABLE
        transport = settings.image_transport
        if transport == "auto":
            transport = "compressed" if image_topic.rstrip("/").endswith("/compressed") else "raw"
        image_type = COMPRESSED_IMAGE if transport == "compressed" else IMAGE
        p = self.participant
        self.topics = {"image": p.topic(image_topic), "points": p.topic(points_topic)}
        # (topic, type, QoS, role): declared when the loop starts, so no sample waits
        self._inputs = [
            (image_topic, image_type, qos, "image"), (points_topic, POINT_CLOUD, qos, "points")
        ]
        if info_topic is not None:
            self.topics["info"] = p.topic(info_topic)
            self._inputs.append((info_topic, CAMERA_INFO, qos, "info"))
        if rosbag.T_cam_lidar is None:
            self._inputs.append((settings.tf_static_topic, TF_MESSAGE, TF_STATIC, "tf"))
        self._score = p.publisher(settings.score_topic, IMAGE, qos)
        self._mask = p.publisher(settings.mask_topic, IMAGE, qos)
        self._status = p.publisher(settings.status_topic, STRING, RELIABLE)
        self._odom = p.publisher(settings.odom_topic, ODOMETRY, RELIABLE)
        self._tf = p.publisher(settings.tf_topic, TF_MESSAGE, RELIABLE)
        self._grid = p.publisher(settings.grid_topic, OCCUPANCY_GRID, RELIABLE)
        self.topics |= {
            "score": p.topic(settings.score_topic),
            "mask": p.topic(settings.mask_topic),
            "status": p.topic(settings.status_topic),
            "odom": p.topic(settings.odom_topic),
            "tf": p.topic(settings.tf_topic),
            "grid": p.topic(settings.grid_topic),
        }

    # -- in ------------------------------------------------------------------------------
    def _queue(self, role: str):
        """The callback of one subscription: a full inbox drops its oldest sample, so a
        node that fell behind catches up on the newest frames."""

        def put(sample: Received) -> None:
            while True:
                try:
                    self._inbox.put_nowait((role, sample))
                    return
                except queue.Full:
                    try:
                        self._inbox.get_nowait()
                        self.stats.dropped_inbox += 1
                    except queue.Empty:
                        pass

        return put

    def _take(self, role: str, sample: Received) -> None:
        """Decode one sample into the pairer or the calibration."""
        stats = self.stats
        stats.received[role] = stats.received.get(role, 0) + 1
        ros_type = {"points": POINT_CLOUD, "info": CAMERA_INFO, "tf": TF_MESSAGE}.get(role)
        try:
            if role == "image":
                ros_type = ros_type_name(sample.key.split("/")[-2])
                if ros_type not in (IMAGE, COMPRESSED_IMAGE):
                    raise ValueError(f"{ros_type} is not an image type")
            msg = self.interfaces.deserialize(sample.payload, ros_type)
        except Exception as exc:  # a malformed sample must not stop the vehicle's node
            stats.bad_messages += 1
            log.warning("%s: message not decoded (%s)", sample.key, exc)
            return
        if role == "image":
            stamp = stamp_seconds(msg.header)
            self.pairer.add_image(Stamped(stamp, (ros_type, msg), sample.arrival))
        elif role == "points":
            self.pairer.add_scan(Stamped(stamp_seconds(msg.header), msg, sample.arrival))
        elif role == "info":
            self._info = self._info or msg
        else:
            self._tree.update(static_transforms(msg))

    # -- calibration ---------------------------------------------------------------------
    def _calibrate(self, image_type: str, image, cloud) -> Calibration | None:
        """The calibration, fixed from the first frame that has everything it needs."""
        if self._calibration is not None:
            return self._calibration
        rosbag = self.config.sources.rosbag
        if "info" in self.topics:
            if self._info is None:
                return self._wait("no CameraInfo yet")
            K, size = camera_matrix(self._info)
        else:
            K, size = np.array(rosbag.K), decode_image(image, image_type).shape[:2]
        if rosbag.T_cam_lidar is not None:
            T = np.array(rosbag.T_cam_lidar)
        else:
            if cloud is None:
                return self._wait("no scan paired yet")
            camera = rosbag.camera_frame or image.header.frame_id.lstrip("/")
            lidar = rosbag.lidar_frame or cloud.header.frame_id.lstrip("/")
            try:
                T = transform_between(self._tree, camera, lidar)
            except KeyError as exc:
                return self._wait(f"{exc.args[0]} yet")
        try:
            self._calibration = Calibration(K=K, T_cam_lidar=T, image_size=size)
        except ValueError as exc:
            raise SourceError(f"ros2: calibration: {exc}") from None
        return self._calibration

    def _wait(self, why: str) -> None:
        if not self._waiting_logged:
            log.warning("ros2: frames wait for the calibration: %s", why)
            self._waiting_logged = True
        return None

    # -- the loop ------------------------------------------------------------------------
    def stop(self) -> None:
        self._stop.set()

    def run(self, session: Session) -> None:
        """Subscribe, then feed the session until ``stop`` (or an interrupt in the calling
        thread)."""
        session.settled = self._publish_pose_and_grid
        self._map = session.map
        for topic, ros_type, qos, role in self._inputs:
            any_type = role == "image"  # Image or CompressedImage, whichever comes
            self.participant.subscribe(topic, ros_type, qos, self._queue(role), any_type)
        while not self._stop.is_set():
            try:
                role, sample = self._inbox.get(timeout=0.05)
            except queue.Empty:
                clock = time.monotonic()
            else:  # a backlog is judged by its own arrival times: its scans are in it
                self._take(role, sample)
                clock = sample.arrival
            for image, scan in self.pairer.ready(clock):
                self._process(session, image, scan)

    def _process(self, session: Session, image: Stamped, scan: Stamped | None) -> None:
        index = self._images
        self._images += 1
        image_type, msg = image.item
        cloud = None if scan is None else scan.item
        calibration = self._calibrate(image_type, msg, cloud)
        if calibration is None:
            self.stats.before_calibration += 1
            return
        if self._t0 is None:
            self._t0 = image.stamp
        where = f"ros2 {self.topics['image']} message {index}"
        frame = frame_from_messages(
            index, image.stamp - self._t0, msg, image_type, cloud, calibration, self._sequence,
            where,
        )
        if isinstance(frame, FrameError):
            self.stats.bad_messages += 1
            log.warning("%s", frame)
            return
        first = session.stats.first_push is None
        if first:  # the traced graph before the first score, as stream does
            session.warm_up(frame)
        stale_after = session.config.online.realtime_stale_s
        fresh = first or time.monotonic() - image.arrival <= stale_after
        self._stamps[index] = (msg.header.stamp, cloud.header.frame_id if cloud else None)
        prediction = session.push(frame, predict=fresh)
        self._pushed += 1
        if prediction.score is not None:
            interfaces = self.interfaces
            self._score.put(interfaces.serialize(
                score_image(interfaces, msg.header, prediction.score), IMAGE
            ))
            threshold = self.config.viz.score_threshold
            self._mask.put(interfaces.serialize(
                mask_image(interfaces, msg.header, prediction.score, threshold), IMAGE
            ))
            self.stats.published += 1
            self.stats.stamp_to_score_ms.append((time.time() - image.stamp) * 1e3)
        self._publish_status(session, index, prediction)

    def _publish_pose_and_grid(self, flight: InFlight) -> None:
        """Odometry, its /tf transform and the grid of a frame whose bookkeeping is done,
        stamped as its image (called by the session, on its bookkeeping thread)."""
        stamp, lidar_frame = self._stamps.pop(flight.frame.index, (None, None))
        if stamp is None or flight.pose is None:
            return
        settings, interfaces = self.config.ros2, self.interfaces
        header = interfaces.new("std_msgs/msg/Header", stamp=stamp, frame_id=settings.odom_frame)
        child = settings.odom_child_frame or (lidar_frame or "").lstrip("/") or "lidar"
        self._odom.put(interfaces.serialize(
            odometry(interfaces, header, child, flight.pose), ODOMETRY
        ))
        self._tf.put(interfaces.serialize(
            tf_message(interfaces, header, child, flight.pose), TF_MESSAGE
        ))
        grid = None if self._map is None else self._map.grid
        if grid is not None and flight.points is not None:
            message = occupancy_grid(interfaces, header, grid.window(), grid.origin, grid.cell_m)
            self._grid.put(interfaces.serialize(message, OCCUPANCY_GRID))

    def _publish_status(self, session: Session, index: int, prediction) -> None:
        trainer, info, latency = session.trainer, prediction.snapshot, prediction.latency_ms
        status = {
            "frame": index,
            "frames": self._pushed,
            "scored": prediction.score is not None,
            "latency_ms": None if latency is None else round(latency, 2),
            "model_version": prediction.model_version,
            "head_steps": None if info is None else info.head_steps,
            "encoder_steps": None if info is None else info.encoder_steps,
            "trainer_head_steps": None if trainer is None else trainer.head_steps,
            "trainer_encoder_steps": None if trainer is None else trainer.encoder_steps,
            "skipped_predictions": session.stats.skipped_predictions,
        }
        self._status.put(self.interfaces.serialize(status_message(self.interfaces, status), STRING))

    def summary(self) -> dict:
        return {"ros2": {**self.stats.summary(self.pairer.unpaired), "topics": self.topics}}

    def close(self) -> None:
        self.participant.close()
