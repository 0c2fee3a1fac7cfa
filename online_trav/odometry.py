"""KISS-ICP LiDAR odometry: ``T_world_lidar`` per scan, world = LiDAR frame at the first scan."""

from __future__ import annotations

import logging
import math
import os
import pickle
import subprocess
import sys
from typing import BinaryIO

import numpy as np
from kiss_icp.config import load_config
from kiss_icp.kiss_icp import KissICP

from online_trav.config import OdometryConfig
from online_trav.deskew import deskew, power
from online_trav.frames import Frame
from online_trav.priority import lower_thread_priority

log = logging.getLogger(__name__)

NO_TIMES = np.empty(0, dtype=np.float64)


def kiss_config(settings: OdometryConfig):
    """A KISS-ICP config from ours (``load_config`` fills the voxel size from the range)."""
    cfg = load_config(None)
    cfg.data.max_range = settings.max_range
    cfg.data.min_range = settings.min_range
    cfg.data.deskew = settings.deskew
    cfg.mapping.max_points_per_voxel = settings.max_points_per_voxel
    cfg.registration.convergence_criterion = settings.convergence_criterion
    cfg.registration.max_num_threads = settings.max_num_threads
    cfg.mapping.voxel_size = settings.voxel_size or settings.max_range / 100.0
    return cfg


class BinnedDeskewICP(KissICP):
    """``KissICP`` whose sweeps are deskewed by ``deskew.deskew`` (in time bins: the same
    motion model to a millimetre, at half of KISS-ICP's deskew CPU), then registered as
    sweeps without times. ``scans``: how many scans the last registered step spanned
    (``odometry.scan_stride``), so that a sweep is deskewed by its own share of it."""

    def register_frame(
        self, frame: np.ndarray, timestamps: np.ndarray, scans: int = 1
    ) -> tuple[np.ndarray, np.ndarray]:
        """KISS-ICP's ``register_frame`` (the deskewed sweep and the points registered),
        deskewed here where the config asks for it."""
        if len(timestamps) and self.config.data.deskew:
            sweep = self.last_delta if scans == 1 else power(self.last_delta, 1.0 / scans)
            frame = deskew(frame, timestamps, sweep)
        return super().register_frame(frame, NO_TIMES)


def step_motion(delta: np.ndarray) -> tuple[float, float]:
    """Translation (m) and rotation angle (deg) of a relative pose."""
    cos_angle = np.clip((np.trace(delta[:3, :3]) - 1.0) / 2.0, -1.0, 1.0)
    return float(np.linalg.norm(delta[:3, 3])), math.degrees(math.acos(cos_angle))


def implausible_step(delta: np.ndarray, dt: float, settings: OdometryConfig) -> str | None:
    """What is wrong with a relative pose ``delta`` taken in ``dt`` seconds when it is faster
    than the vehicle can move or turn (for warnings and label reasons), else None."""
    dt = max(dt, 1e-6)
    metres, degrees = step_motion(delta)
    if metres / dt <= settings.max_speed_mps and degrees / dt <= settings.max_turn_rate_dps:
        return None
    return (
        f"odometry jumped {metres:.2f} m and {degrees:.1f} deg in {dt:.3f} s"
        f" ({metres / dt:.0f} m/s, {degrees / dt:.0f} deg/s)"
    )


def _serve(
    settings: OdometryConfig, requests: BinaryIO, replies: BinaryIO, nice: int = 0
) -> None:
    """The child process of ``ChildICP``: registers each (points, times) it is sent and
    sends back the pose, or the exception, until its input ends or it is sent None. It runs
    ``nice`` steps nicer, and so do the registration threads it starts."""
    lower_thread_priority(nice)
    icp = BinnedDeskewICP(kiss_config(settings))
    while True:
        try:
            request = pickle.load(requests)
        except EOFError:
            return
        if request is None:
            return
        try:
            icp.register_frame(*request)
            reply = icp.last_pose
        except Exception as exc:  # noqa: BLE001 - raised in the parent
            reply = exc
        pickle.dump(reply, replies, protocol=pickle.HIGHEST_PROTOCOL)
        replies.flush()


class ChildICP:
    """KISS-ICP in a process of its own, with ``BinnedDeskewICP``'s ``register_frame`` and
    ``last_pose``. Its registration holds the GIL for the whole scan (a Python thread beside
    it ran at 16% of its speed), so on a thread it would stall the predictor; a process
    leaves the interpreter free. A plain ``python -m`` child on pipes of its own, so that
    nothing of the caller's main module is imported again there (as multiprocessing would).
    ``nice``: how much nicer than the caller it runs."""

    def __init__(self, settings: OdometryConfig, nice: int = 0) -> None:
        to_child, self._requests = _pipe()
        self._replies, from_child = _pipe()
        self._process = subprocess.Popen(
            [sys.executable, "-m", "online_trav.odometry", settings.model_dump_json(),
             str(to_child.fileno()), str(from_child.fileno()), str(nice)],
            pass_fds=(to_child.fileno(), from_child.fileno()),
        )
        to_child.close()
        from_child.close()
        self.last_pose = np.eye(4)

    def register_frame(self, xyz: np.ndarray, times: np.ndarray, scans: int = 1) -> None:
        try:
            pickle.dump((xyz, times, scans), self._requests, protocol=pickle.HIGHEST_PROTOCOL)
            self._requests.flush()
            reply = pickle.load(self._replies)
        except (BrokenPipeError, EOFError) as exc:
            code = self._process.poll()
            raise RuntimeError(f"the KISS-ICP process ended (exit code {code})") from exc
        if isinstance(reply, Exception):
            raise reply
        self.last_pose = reply

    def close(self) -> None:
        try:
            pickle.dump(None, self._requests)
            self._requests.close()
        except BrokenPipeError:
            pass
        try:
            self._process.wait(timeout=10)
        except subprocess.TimeoutExpired:
            self._process.kill()
        self._replies.close()


def _pipe() -> tuple[BinaryIO, BinaryIO]:
    """(read end, write end) of a new pipe, as binary files."""
    read, write = os.pipe()
    return os.fdopen(read, "rb"), os.fdopen(write, "wb")


class Odometry:
    """Registers each frame's scan; frames without a scan pass through without a pose.

    A step faster than the configured speed or turn rate is logged as an implausible jump
    and counted in ``jumps``; the pose is still returned because KISS-ICP has already
    committed it to its map, and the labeler, applying the same ``implausible_step`` test,
    leaves the frames whose labels would use it unlabeled. ``child_process`` registers in a
    ``ChildICP`` (for callers that run odometry on a thread beside other Python work),
    ``nice`` steps nicer than the caller.
    """

    def __init__(
        self, settings: OdometryConfig, child_process: bool = False, nice: int = 0
    ) -> None:
        self.settings = settings
        self.icp = (
            ChildICP(settings, nice)
            if child_process
            else BinnedDeskewICP(kiss_config(settings))
        )
        self.jumps = 0
        self._last_time: float | None = None  # of the last registered scan
        self._step = np.eye(4)  # the motion between the last two registered scans
        self._step_s = 0.0  # and the seconds between them
        self._step_scans = 1  # the scans that step spanned
        self._skipped = 0  # scans since the last registered one
        self.last_pose = np.eye(4)  # the pose of the last scan, registered or carried on

    def close(self) -> None:
        """End the child process, if any."""
        if isinstance(self.icp, ChildICP):
            self.icp.close()

    def update(self, frame: Frame) -> np.ndarray | None:
        """The frame's pose: registered, or on every ``scan_stride``-th scan only, and the
        poses between carried on at the last registered motion."""
        if not frame.has_scan:
            return None
        if self._step_s > 0.0 and self._skipped + 1 < self.settings.scan_stride:
            self._skipped += 1  # once a registered step gives the motion to carry on at
            self.last_pose = self._carried_on(frame.time)
            return self.last_pose.copy()
        scans, self._skipped = self._skipped + 1, 0
        xyz = np.ascontiguousarray(frame.scan[:, :3], dtype=np.float64)
        times = NO_TIMES
        if self.settings.deskew and frame.point_times is not None:
            times = np.ascontiguousarray(frame.point_times, dtype=np.float64)
        previous = self.icp.last_pose
        # KISS-ICP guesses a step like the last one: the first strided step, two scans
        # after a one-scan step, starts half a step short, once
        self.icp.register_frame(xyz, times, self._step_scans)
        pose = self.icp.last_pose.copy()
        self.last_pose = pose.copy()
        self._step, self._step_scans = np.linalg.inv(previous) @ pose, scans
        self._check_jump(frame, self._step)
        if self._last_time is not None:
            self._step_s = frame.time - self._last_time
        self._last_time = frame.time
        return pose

    def _carried_on(self, time: float) -> np.ndarray:
        """The pose at ``time`` after the last registered scan, at the constant motion of the
        last registered step (KISS-ICP's own prediction for its next scan)."""
        fraction = (time - self._last_time) / self._step_s
        return self.icp.last_pose @ power(self._step, fraction)

    def _check_jump(self, frame: Frame, delta: np.ndarray) -> None:
        if self._last_time is None:
            return
        jump = implausible_step(delta, frame.time - self._last_time, self.settings)
        if jump is not None:
            self.jumps += 1
            log.warning(
                "frame %d: %s; registration is probably wrong here (the frames around it get"
                " no label)",
                frame.index,
                jump,
            )


if __name__ == "__main__":  # the ChildICP process: settings JSON, request fd, reply fd, nice
    _serve(
        OdometryConfig.model_validate_json(sys.argv[1]),
        os.fdopen(int(sys.argv[2]), "rb"),
        os.fdopen(int(sys.argv[3]), "wb"),
        int(sys.argv[4]),
    )


class Drift:
    """Odometry against a source's ground-truth poses (both start at the first frame's
    LiDAR frame): the path driven, the largest and last position errors and their RMSE
    over the frames, so that a change to the world or the odometry shows whether KISS-ICP
    still tracks."""

    def __init__(self) -> None:
        self.path_m = self.worst_m = self.final_m = self._squares = 0.0
        self.frames = 0
        self._last: np.ndarray | None = None

    def add(self, estimate: np.ndarray | None, truth: np.ndarray | None) -> None:
        if estimate is None or truth is None:
            return
        position = truth[:3, 3]
        if self._last is not None:
            self.path_m += float(np.linalg.norm(position - self._last))
        self._last = position
        self.final_m = float(np.linalg.norm(estimate[:3, 3] - position))
        self.worst_m = max(self.worst_m, self.final_m)
        self._squares += self.final_m**2
        self.frames += 1

    def summary(self) -> dict | None:
        """None where no frame had both poses."""
        if not self.frames:
            return None
        per_path = self.worst_m / self.path_m if self.path_m else None
        return {
            "frames": self.frames,
            "path_m": round(self.path_m, 3),
            "worst_error_m": round(self.worst_m, 4),
            "final_error_m": round(self.final_m, 4),
            "worst_error_per_path": per_path,
            "rmse_m": round(float(np.sqrt(self._squares / self.frames)), 4),
        }
