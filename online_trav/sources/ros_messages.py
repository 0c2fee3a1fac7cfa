"""Decoding of the ROS sensor messages the rosbag source reads (ROS 1 and ROS 2 field names)."""

from __future__ import annotations

import cv2
import numpy as np

from online_trav.frames import Calibration, Frame
from online_trav.sources.base import FrameError
from online_trav.sources.io import valid_points, valid_rows
from online_trav.sources.rellis import quaternion_pose

# sensor_msgs/PointField datatypes
POINT_FIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
TIME_FIELDS = ("t", "time", "timestamp", "time_stamp")
INTENSITY_FIELDS = ("intensity", "reflectivity", "i")


def field(msg, name: str):
    """A message field under its ROS 2 (lower-case) or ROS 1 (upper-case) name."""
    if hasattr(msg, name):
        return getattr(msg, name)
    return getattr(msg, name.upper())


def stamp_seconds(header) -> float:
    stamp = header.stamp
    nsec = stamp.nanosec if hasattr(stamp, "nanosec") else stamp.nsec
    return stamp.sec + nsec * 1e-9


def decode_image(msg, msgtype: str) -> np.ndarray:
    """sensor_msgs/Image or CompressedImage to H x W x 3 uint8 RGB."""
    if msgtype.endswith("CompressedImage"):
        image = cv2.imdecode(np.frombuffer(msg.data, np.uint8), cv2.IMREAD_COLOR)
        if image is None:
            raise FrameError(f"compressed image ({msg.format}) could not be decoded")
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
    if msg.encoding not in channels:
        raise FrameError(
            f"image encoding {msg.encoding!r} is not supported ({', '.join(channels)})"
        )
    n = channels[msg.encoding]
    rows = np.frombuffer(msg.data, np.uint8).reshape(msg.height, msg.step)
    image = rows[:, : msg.width * n].reshape(msg.height, msg.width, n)
    convert = {
        "bgr8": cv2.COLOR_BGR2RGB,
        "rgba8": cv2.COLOR_RGBA2RGB,
        "bgra8": cv2.COLOR_BGRA2RGB,
        "mono8": cv2.COLOR_GRAY2RGB,
    }
    if msg.encoding in convert:
        return cv2.cvtColor(np.ascontiguousarray(image), convert[msg.encoding])
    return image.copy()


def decode_cloud(msg) -> tuple[np.ndarray, np.ndarray | None]:
    """sensor_msgs/PointCloud2 to an N x 4 float32 scan and per-point times (s from the first)."""
    fields = {f.name: f for f in msg.fields}
    missing = [a for a in "xyz" if a not in fields]
    if missing:
        raise FrameError(f"point cloud has no {', '.join(missing)} field")
    endian = ">" if msg.is_bigendian else "<"
    names, formats, offsets = [], [], []
    for f in msg.fields:
        if f.datatype in POINT_FIELD_TYPES and f.count == 1:
            names.append(f.name)
            formats.append(endian + POINT_FIELD_TYPES[f.datatype])
            offsets.append(f.offset)
    dtype = np.dtype(
        {"names": names, "formats": formats, "offsets": offsets, "itemsize": msg.point_step}
    )
    count = msg.width * msg.height
    data = np.frombuffer(msg.data, np.uint8)
    if data.size < count * msg.point_step:
        raise FrameError(f"point cloud data holds {data.size} bytes for {count} points")
    points = np.frombuffer(data[: count * msg.point_step].tobytes(), dtype=dtype)
    intensity = next((points[n] for n in INTENSITY_FIELDS if n in fields), np.zeros(count))
    scan = np.stack([points["x"], points["y"], points["z"], intensity], axis=1).astype(np.float32)
    time_name = next((n for n in TIME_FIELDS if n in fields), None)
    times = None
    if time_name is not None:
        times = points[time_name].astype(np.float64)
        if times.max(initial=0) > 1e6:  # integer nanoseconds (Ouster) rather than seconds
            times = times * 1e-9
        times = times - times.min(initial=0)
    return scan, times


def camera_matrix(msg) -> tuple[np.ndarray, tuple[int, int]]:
    """K and (height, width) of a sensor_msgs/CameraInfo."""
    return np.asarray(field(msg, "k"), dtype=np.float64).reshape(3, 3), (msg.height, msg.width)


def static_transforms(msg) -> dict[str, tuple[str, np.ndarray]]:
    """child frame -> (parent frame, T_parent_child) of a tf2_msgs/TFMessage."""
    out = {}
    for tf in msg.transforms:
        r, t = tf.transform.rotation, tf.transform.translation
        out[tf.child_frame_id.lstrip("/")] = (
            tf.header.frame_id.lstrip("/"),
            quaternion_pose(
                {"w": r.w, "x": r.x, "y": r.y, "z": r.z}, {"x": t.x, "y": t.y, "z": t.z}
            ),
        )
    return out


def transform_between(
    tree: dict[str, tuple[str, np.ndarray]], target: str, source: str
) -> np.ndarray:
    """T_target_source from a tf tree, by walking both frames up to a common root."""

    def to_root(frame: str) -> dict[str, np.ndarray]:
        chain, T, seen = {frame: np.eye(4)}, np.eye(4), {frame}
        while frame in tree:
            frame, T_parent_child = tree[frame][0], tree[frame][1]
            if frame in seen:
                break
            T = T_parent_child @ T
            chain[frame] = T
            seen.add(frame)
        return chain

    up_target, up_source = to_root(target), to_root(source)
    common = next((f for f in up_source if f in up_target), None)
    if common is None:
        raise KeyError(f"no /tf_static chain links {source!r} to {target!r}")
    return np.linalg.inv(up_target[common]) @ up_source[common]


def frame_from_messages(
    index: int,
    time: float,
    image_msg,
    image_type: str,
    cloud_msg,
    calibration: Calibration,
    sequence: str,
    where: str,
) -> Frame | FrameError:
    """One frame from an image message and its paired cloud (or None), as the ``rosbag:``
    source and the ROS 2 node build it; a message that cannot be decoded is a FrameError
    naming ``where``."""
    try:
        image = decode_image(image_msg, image_type)
        if image.shape[:2] != calibration.image_size:
            raise FrameError(
                f"image is {image.shape[1]}x{image.shape[0]}, camera info says"
                f" {calibration.width}x{calibration.height}"
            )
        scan = times = None
        if cloud_msg is not None:
            scan, times = decode_cloud(cloud_msg)
            if times is not None:
                times = times[valid_rows(scan)]
            scan = valid_points(scan, where)
    except FrameError as exc:
        return FrameError(f"{where}: {exc}")
    return Frame(
        index=index,
        time=time,
        image=image,
        scan=scan,
        point_times=times,
        calibration=calibration,
        sequence=sequence,
    )
