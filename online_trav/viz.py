"""Everything that talks to rerun.

``--viz`` targets: ``save:PATH.rrd`` (a recording file), ``serve[:PORT]`` or
``serve:HOST:PORT`` (a gRPC proxy that viewers connect to; loopback unless a host is given),
``none``. ``serve`` runs rerun's own headless server as a child process, because the SDK's
in-process server always listens on every interface; under ``online_trav.watchdog``, so
that it ends with the stream even when the stream is killed.
"""

from __future__ import annotations

import logging
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import rerun as rr

from online_trav.config import VizConfig
from online_trav.eval.score_images import score_image
from online_trav.frames import Frame, LabeledFrame
from online_trav.mapping import RollingGrid, ScoredPoints
from online_trav.stub_viewer import NoViewer
from online_trav.viz_blueprint import CALIBRATED_CAMERA, UNCALIBRATED_CAMERA, blueprint

log = logging.getLogger(__name__)

DEFAULT_PORT = 9876
LOOPBACK = "127.0.0.1"
SERVER_START_TIMEOUT_S = 10.0
SERVER_STOP_TIMEOUT_S = 5.0


@dataclass(frozen=True)
class VizTarget:
    kind: str  # "save", "serve" or "none"
    path: Path | None = None
    host: str = LOOPBACK
    port: int = DEFAULT_PORT


def parse_viz(spec: str) -> VizTarget:
    """Parse a ``--viz`` value; errors say what forms are accepted."""
    kind, _, rest = spec.partition(":")
    if kind == "none" and not rest:
        return VizTarget("none")
    if kind == "save" and rest:
        if Path(rest).is_dir():
            raise ValueError(f"--viz {spec!r}: {rest} is a folder; give a file, PATH.rrd")
        return VizTarget("save", path=Path(rest))
    if kind == "serve":
        host, _, port = rest.rpartition(":") if ":" in rest else ("", "", rest)
        try:
            number = int(port or DEFAULT_PORT)
        except ValueError:
            number = None
        if number is not None and not 0 < number < 65536:
            raise ValueError(f"--viz {spec!r}: port {number} is not in 1 to 65535")
        if number is not None:
            return VizTarget("serve", host=host or LOOPBACK, port=number)
    raise ValueError(
        f"--viz {spec!r}: expected save:PATH.rrd, serve[:PORT], serve:HOST:PORT or none"
    )


def rerun_executable() -> str:
    """The ``rerun`` command of the running interpreter's environment (a venv called by its
    full path has its bin/ off PATH), else the one on PATH; FileNotFoundError otherwise."""
    beside = Path(sys.executable).parent / "rerun"
    if beside.is_file() and os.access(beside, os.X_OK):
        return str(beside)
    found = shutil.which("rerun")
    if found is None:
        raise FileNotFoundError(
            f"--viz serve needs the `rerun` command of rerun-sdk: not found in {beside.parent}"
            " nor on PATH"
        )
    return found


def _port_in_use(host: str, port: int) -> bool:
    with socket.socket() as sock:
        return sock.connect_ex((host, port)) == 0


def _stop_group(process: subprocess.Popen) -> None:
    """Stop the server and everything it started: ``rerun`` is a launcher that runs the
    real server as its child, so terminating only the launcher would leave that running."""
    _signal_group(process.pid, signal.SIGTERM)
    deadline = time.monotonic() + SERVER_STOP_TIMEOUT_S
    while time.monotonic() < deadline:
        process.poll()  # reap the launcher, so only live members keep the group
        if not _group_alive(process.pid):
            return
        time.sleep(0.05)
    _signal_group(process.pid, signal.SIGKILL)
    process.wait()


def _signal_group(pgid: int, signum: int) -> None:
    try:
        os.killpg(pgid, signum)
    except ProcessLookupError:
        pass


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    return True


def _wait_for_port(host: str, port: int, process: subprocess.Popen) -> None:
    deadline = time.monotonic() + SERVER_START_TIMEOUT_S
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"rerun server exited with code {process.returncode}")
        if _port_in_use(host, port):
            return
        time.sleep(0.1)
    raise RuntimeError(
        f"rerun server did not listen on {host}:{port} within {SERVER_START_TIMEOUT_S:.0f} s"
    )


def height_colors(z: np.ndarray) -> np.ndarray:
    """Turbo-like RGB colours by height, spread over the scan's 2nd-98th percentile."""
    lo, hi = np.percentile(z, [2, 98]) if len(z) else (0.0, 1.0)
    t = np.clip((z - lo) / max(hi - lo, 1e-6), 0, 1)
    rgb = np.stack(
        [
            np.clip(1.5 - abs(4 * t - 3), 0, 1),
            np.clip(1.5 - abs(4 * t - 2), 0, 1),
            np.clip(1.5 - abs(4 * t - 1), 0, 1),
        ],
        axis=1,
    )
    return (rgb * 255).astype(np.uint8)


def score_colors(score: np.ndarray) -> np.ndarray:
    """Turbo RGB (N x 3 uint8) of scores in [0, 1], as the score heatmap has them."""
    return score_image(np.ravel(score)[:, None]).reshape(-1, 3)


LABEL_CLASSES = [
    rr.AnnotationInfo(0, "unlabeled", (0, 0, 0, 0)),
    rr.AnnotationInfo(1, "positive", (0, 220, 0, 140)),
    rr.AnnotationInfo(255, "ignore", (90, 90, 90, 140)),
]
CONTACT_KEPT, CONTACT_OCCLUDED, NOISE = (0, 220, 0), (230, 30, 30), (255, 0, 255)

GROUND_TRUTH_CLASSES = [
    rr.AnnotationInfo(0, "not traversable", (220, 40, 40, 110)),
    rr.AnnotationInfo(1, "traversable", (40, 120, 255, 110)),
    rr.AnnotationInfo(255, "ignore", (90, 90, 90, 110)),
]


class Viewer:
    """Logs frames under ``world/``: LiDAR pose, scan, trajectory, camera pinhole and image;
    labels, predictions, ground truth and time series over them. ``--viz none`` gets a
    ``NoViewer`` instead (``open_viewer``)."""

    enabled = True

    def __init__(self, target: VizTarget, settings: VizConfig, app_id: str = "online-trav"):
        if target.kind == "none":
            raise ValueError("a Viewer records or serves; for --viz none use open_viewer")
        self.target = target
        self.settings = settings
        self.server: subprocess.Popen | None = None
        self.trajectory: list[np.ndarray] = []
        self.rec = rr.RecordingStream(app_id)
        self.camera = CALIBRATED_CAMERA  # the camera entity the layout was sent for
        layout = self.layout()
        if target.kind == "save":
            target.path.parent.mkdir(parents=True, exist_ok=True)
            self.rec.save(str(target.path), default_blueprint=layout)
        elif target.kind == "serve":
            self._serve(target.host, target.port, layout)
        self.rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    def layout(self) -> rr.blueprint.Blueprint:
        """The layout sent with the recording or stream (``viz_blueprint``)."""
        return blueprint(self.camera, jpeg=self.settings.jpeg_quality is not None)

    def _serve(self, host: str, port: int, layout: rr.blueprint.Blueprint) -> None:
        exe = rerun_executable()
        reach = host if host not in ("0.0.0.0", "::") else LOOPBACK
        if _port_in_use(reach, port):
            raise ValueError(
                f"--viz serve: port {port} on {reach} is already in use (a rerun server left"
                " running?); stop it or choose another port with serve:PORT"
            )
        watchdog = [sys.executable, "-m", "online_trav.watchdog", str(os.getpid())]
        self.server = subprocess.Popen(
            [*watchdog, exe, "--serve-grpc", "--bind", host, "--port", str(port)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,  # its own process group, stopped as a whole on close
        )
        try:
            _wait_for_port(reach, port, self.server)
        except RuntimeError:
            _stop_group(self.server)
            raise
        url = f"rerun+http://{reach}:{port}/proxy"
        self.rec.connect_grpc(url, default_blueprint=layout)
        log.warning("rerun is serving on %s; open it with: rerun --connect %s", url, url)

    def set_frame(self, frame: Frame) -> None:
        self.rec.set_time("frame", sequence=frame.index)
        self.rec.set_time("sensor_time", duration=frame.time)

    def log_frame(self, frame: Frame, T_world_lidar: np.ndarray | None) -> None:
        """The sensors of one frame, placed in the world by the odometry pose."""
        self.set_frame(frame)
        if T_world_lidar is not None:
            self.rec.log(
                "world/lidar",
                rr.Transform3D(translation=T_world_lidar[:3, 3], mat3x3=T_world_lidar[:3, :3]),
            )
            self.trajectory.append(T_world_lidar[:3, 3].copy())
            self.rec.log(
                "world/trajectory",
                rr.LineStrips3D([np.array(self.trajectory)], colors=[255, 200, 0]),
            )
        if frame.has_scan:
            self.log_scan(frame.scan)
        if frame.image is not None:
            self.log_camera(frame)

    def log_scan(self, scan: np.ndarray) -> None:
        step = max(1, int(np.ceil(len(scan) / self.settings.max_points)))
        pts = scan[::step, :3]
        self.rec.log(
            "world/lidar/scan", rr.Points3D(pts, colors=height_colors(pts[:, 2]), radii=0.03)
        )

    def log_camera(self, frame: Frame) -> None:
        calib = frame.calibration
        if calib is not None:
            T_lidar_cam = np.linalg.inv(calib.T_cam_lidar)
            self.rec.log(
                "world/lidar/camera",
                rr.Transform3D(translation=T_lidar_cam[:3, 3], mat3x3=T_lidar_cam[:3, :3]),
            )
            self.rec.log(
                "world/lidar/camera",
                rr.Pinhole(image_from_camera=calib.K, resolution=[calib.width, calib.height]),
            )
        elif self.camera != UNCALIBRATED_CAMERA:  # the layout's image views look elsewhere
            self.camera = UNCALIBRATED_CAMERA
            self.rec.send_blueprint(self.layout())
        self.rec.log(self.image_path(calib is not None), self.rgb(frame.image))

    def rgb(self, image: np.ndarray) -> rr.Image | rr.EncodedImage:
        """An RGB image as the recording stores it: JPEG unless ``viz.jpeg_quality`` is None."""
        picture = rr.Image(image)
        quality = self.settings.jpeg_quality
        return picture if quality is None else picture.compress(jpeg_quality=quality)

    @staticmethod
    def image_path(has_calibration: bool = True) -> str:
        """Where the camera image lives (under the pinhole when the camera is calibrated)."""
        return f"{CALIBRATED_CAMERA if has_calibration else UNCALIBRATED_CAMERA}/image"

    def _overlays(self, frame: Frame) -> str:
        """Where the layers over the frame's image live (beside the image), at its time."""
        self.set_frame(frame)
        return self.image_path(frame.calibration is not None).rsplit("/", 1)[0]

    def log_label(self, labeled: LabeledFrame) -> None:
        """A label at its frame's time: the PU mask over the image and, when the labeler kept its
        detail, the contact points (kept green, occluded red) and the returns removed as noise.
        A provisional label shows its mask alone, under ``provisional_label``."""
        path = self._overlays(labeled.frame)
        entity = f"{path}/provisional_label" if labeled.provisional else f"{path}/label"
        self.rec.log(entity, rr.AnnotationContext(LABEL_CLASSES), static=True)
        self.rec.log(entity, rr.SegmentationImage(labeled.pu_mask))
        detail = labeled.info.get("detail")
        if detail is None or labeled.provisional:
            return
        points, visible = detail.contacts.reshape(-1, 3), detail.visible.reshape(-1)
        for name, keep, color in (
            ("kept", visible, CONTACT_KEPT),
            ("occluded", ~visible, CONTACT_OCCLUDED),
        ):
            self.rec.log(
                f"world/lidar/contacts/{name}", rr.Points3D(points[keep], colors=color, radii=0.08)
            )
        self.rec.log("world/lidar/noise", rr.Points3D(detail.noise, colors=NOISE, radii=0.05))

    def log_prediction(self, frame: Frame, score: np.ndarray, threshold: float) -> None:
        """The score heatmap and the thresholded traversable mask over the frame's image."""
        path = self._overlays(frame)
        self.rec.log(f"{path}/score", self.rgb(score_image(score)))
        self.rec.log(f"{path}/traversable", rr.AnnotationContext(LABEL_CLASSES), static=True)
        self.rec.log(
            f"{path}/traversable", rr.SegmentationImage((score >= threshold).astype(np.uint8))
        )

    def log_ground_truth(self, frame: Frame) -> None:
        """The source's ground-truth mask over the frame's image, where the source has one."""
        if frame.gt_mask is None:
            return
        path = self._overlays(frame)
        context = rr.AnnotationContext(GROUND_TRUTH_CLASSES)
        self.rec.log(f"{path}/ground_truth", context, static=True)
        self.rec.log(f"{path}/ground_truth", rr.SegmentationImage(frame.gt_mask))

    def log_scored_points(self, frame: Frame, points: ScoredPoints) -> None:
        """The points the grid fused from this frame, in the LiDAR frame, coloured by the
        score of their pixel (turbo: blue 0, red 1), under ``world/lidar/scored``."""
        self.set_frame(frame)
        step = max(1, int(np.ceil(len(points.score) / self.settings.max_points)))
        colors = score_colors(points.score[::step])
        self.rec.log(
            "world/lidar/scored", rr.Points3D(points.lidar[::step], colors=colors, radii=0.04)
        )

    def log_grid(self, frame: Frame, grid: RollingGrid, ground_z: float) -> None:
        """The traversability grid as a textured square on the ground of the odometry frame
        (``world/grid``, beside the trajectory): turbo by fused score, unknown cells
        transparent; ``ground_z``: the height it lies at."""
        self.set_frame(frame)
        window = grid.window()  # rows along x, columns along y
        known = np.isfinite(window)
        texture = np.zeros((*window.shape, 4), np.uint8)
        texture[known, :3] = score_colors(window[known])
        texture[known, 3] = 255
        (x0, y0), side = grid.origin, grid.n * grid.cell_m
        corners = np.array(
            [
                [x0, y0, ground_z],
                [x0 + side, y0, ground_z],
                [x0 + side, y0 + side, ground_z],
                [x0, y0 + side, ground_z],
            ]
        )
        self.rec.log(
            "world/grid",
            rr.Mesh3D(
                vertex_positions=corners,
                triangle_indices=[[0, 1, 2], [0, 2, 3]],
                vertex_texcoords=[[0, 0], [0, 1], [1, 1], [1, 0]],  # (column, row) of the texture
                albedo_texture=texture,
            ),
        )

    def log_scalars(self, frame: Frame, values: dict[str, float | None]) -> None:
        """Time series (losses, replay size, model version, latencies, the running prequential
        figures) under ``metrics/``; None values are left out."""
        self.set_frame(frame)
        for name, value in values.items():
            if value is not None:
                self.rec.log(f"metrics/{name}", rr.Scalars(float(value)))

    def close(self) -> None:
        self.rec.flush()
        self.rec.disconnect()
        if self.server is not None:
            _stop_group(self.server)
            self.server = None


def open_viewer(spec: str, settings: VizConfig) -> Viewer | NoViewer:
    """The viewer a ``--viz`` value asks for: ``none`` gets the stand-in that shows nothing."""
    target = parse_viz(spec)
    return NoViewer() if target.kind == "none" else Viewer(target, settings)
