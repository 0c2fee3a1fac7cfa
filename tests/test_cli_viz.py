"""The command line on the KITTI drive, the rerun recording it writes, and the presets."""

from __future__ import annotations

import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from online_trav.cli import app
from online_trav.config import Config, ConfigError, load_config
from online_trav.frames import Calibration, Frame
from online_trav.viz import Viewer, parse_viz

REPO = Path(__file__).resolve().parents[1]
runner = CliRunner()


def test_info_json_has_the_documented_keys(kitti_dir):
    result = runner.invoke(app, ["info", f"kitti:{kitti_dir}", "--json", "--stride", "2"])
    assert result.exit_code == 0, result.output
    info = json.loads(result.stdout)
    assert info["frames"] == 39 and info["total_frames"] == 78
    assert info["rate_hz"] == pytest.approx(10.0)
    assert info["image_size"] == [1242, 375] and info["has_lidar"] is True
    assert info["calibration"]["fx"] == pytest.approx(721.5377)


def test_stream_writes_a_recording_rerun_accepts(kitti_dir, tmp_path):
    rrd = tmp_path / "x.rrd"
    result = runner.invoke(
        app,
        [
            "stream",
            f"kitti:{kitti_dir}",
            "--no-learn",
            "--viz",
            f"save:{rrd}",
            "--stop",
            "6",
            "--set",
            "viz.max_points=5000",
            "--out",
            str(tmp_path / "run"),
        ],
    )
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["frames"] == 6 and summary["posed"] == 6 and summary["skipped"] == 0
    assert rrd.stat().st_size > 10_000
    verify = subprocess.run(
        [shutil.which("rerun"), "rrd", "verify", str(rrd)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert verify.returncode == 0, verify.stderr


def _printed(rrd: Path) -> str:
    """``rerun rrd print -vvv``: every chunk of the recording and its blueprint, with data."""
    printed = subprocess.run(
        [shutil.which("rerun"), "rrd", "print", "-vvv", str(rrd)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert printed.returncode == 0, printed.stderr
    return printed.stdout


def test_a_recording_carries_the_layout(tmp_path):
    # the three camera views side by side, the running figures and the world (viz_blueprint)
    rrd = tmp_path / "x.rrd"
    viewer = Viewer(parse_viz(f"save:{rrd}"), Config().viz)
    calib = Calibration(np.diag([20.0, 20.0, 1.0]), np.eye(4), (16, 24))
    image = np.zeros((16, 24, 3), np.uint8)
    viewer.log_frame(Frame(0, 0.0, image, calibration=calib), np.eye(4))
    viewer.close()
    text = _printed(rrd)
    assert "Blueprint" in text and "make_default: true" in text
    for name in ("score", "label", "ground truth"):
        assert f"{name} over the image" in text
    for overlay in ("score", "label", "ground_truth"):
        assert f"+ world/lidar/camera/{overlay}" in text
    assert "+ world/lidar/camera/image" in text and "EncodedImage:draw_order" in text
    assert "metrics/prequential" in text and "+ metrics/trainer/**" in text
    assert "+ world/**" in text and "world: trajectory, points, grid" in text
    assert "+ camera/score" not in text

    # an uncalibrated camera logs its image under camera/: the layout follows it there
    rrd = tmp_path / "y.rrd"
    viewer = Viewer(parse_viz(f"save:{rrd}"), Config().viz)
    viewer.log_frame(Frame(0, 0.0, image), None)
    viewer.close()
    assert "+ camera/score" in _printed(rrd)


def test_viz_specs_parse_and_default_to_loopback():
    assert parse_viz("none").kind == "none"
    assert parse_viz("save:a/b.rrd").path == Path("a/b.rrd")
    assert parse_viz("serve").host == "127.0.0.1" and parse_viz("serve").port == 9876
    assert parse_viz("serve:9000").port == 9000 and parse_viz("serve:9000").host == "127.0.0.1"
    explicit = parse_viz("serve:0.0.0.0:9001")
    assert (explicit.host, explicit.port) == ("0.0.0.0", 9001)
    with pytest.raises(ValueError, match="expected save:PATH.rrd"):
        parse_viz("spawn")


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return sock.getsockname()[1]


def _listening_addresses(port: int) -> set[str]:
    """Local addresses in LISTEN state on ``port`` (from /proc/net/tcp and tcp6)."""
    found = set()
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in Path(table).read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            address, port_hex = local.rsplit(":", 1)
            if state == "0A" and int(port_hex, 16) == port:
                found.add(address)
    return found


def test_serve_binds_loopback_only():
    port = _free_port()
    viewer = Viewer(parse_viz(f"serve:{port}"), Config().viz)
    try:
        assert _listening_addresses(port) == {"0100007F"}  # 127.0.0.1, nothing else
        calib = Calibration(np.diag([20.0, 20.0, 1.0]), np.eye(4), (16, 24))
        viewer.log_frame(
            Frame(
                0,
                0.0,
                np.zeros((16, 24, 3), np.uint8),
                scan=np.ones((10, 4), np.float32),
                calibration=calib,
            ),
            np.eye(4),
        )
    finally:
        viewer.close()


def _serve_pids(port: int) -> list[int]:
    """Processes of a rerun server on ``port`` (launcher and binary), from /proc."""
    pids = []
    for cmdline in Path("/proc").glob("[0-9]*/cmdline"):
        try:
            args = cmdline.read_bytes().split(b"\0")
        except OSError:
            continue
        if b"--serve-grpc" in args and str(port).encode() in args:
            pids.append(int(cmdline.parent.name))
    return pids


@pytest.fixture()
def port():
    """A free port; a server a failing test left on it is stopped, by its process id."""
    free = _free_port()
    yield free
    for pid in _serve_pids(free):
        os.kill(pid, signal.SIGKILL)


def test_close_stops_the_server_and_what_it_started(port):
    viewer = Viewer(parse_viz(f"serve:{port}"), Config().viz)
    assert _serve_pids(port)
    viewer.close()
    assert not _listening_addresses(port) and not _serve_pids(port)


def test_sigterm_of_a_serving_stream_stops_its_server(drive, tmp_path, port):
    command = [sys.executable, "-m", "online_trav.cli", "stream", f"kitti:{drive}?rate=0.5"]
    run = tmp_path / "run"  # tmp_path holds the drive: a folder of the user's own
    command += ["--realtime", "--no-learn", "--viz", f"serve:{port}", "--out", str(run)]
    stream = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not _listening_addresses(port) and time.monotonic() < deadline:
            time.sleep(0.2)
        time.sleep(2.0)  # past the session's start, into the paced frames
        stream.send_signal(signal.SIGTERM)
        assert stream.wait(timeout=60) == 0
    finally:
        stream.kill()
    assert json.loads((run / "summary.json").read_text())["interrupted"] == "SIGTERM"
    assert not _listening_addresses(port) and not _serve_pids(port)


def test_sigkill_of_a_serving_stream_stops_its_server(drive, port):
    command = [sys.executable, "-m", "online_trav.cli", "stream", f"kitti:{drive}?rate=0.2"]
    command += ["--realtime", "--no-learn", "--viz", f"serve:{port}"]
    stream = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 60
        while not _listening_addresses(port) and time.monotonic() < deadline:
            time.sleep(0.2)
        assert _serve_pids(port)
    finally:
        stream.kill()  # SIGKILL: the stream closes nothing
        stream.wait()
    deadline = time.monotonic() + 10
    while (_serve_pids(port) or _listening_addresses(port)) and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not _listening_addresses(port) and not _serve_pids(port)


def test_viz_targets_that_cannot_work_are_one_error_line(drive, tmp_path):
    for spec, problem in (
        ("serve:99999", "port 99999 is not in 1 to 65535"),
        ("serve:0", "port 0 is not in 1 to 65535"),
        (f"save:{tmp_path}", f"{tmp_path} is a folder"),
    ):
        result = runner.invoke(app, ["stream", f"kitti:{drive}", "--no-learn", "--viz", spec])
        assert result.exit_code == 2 and "Traceback" not in result.output, result.output
        assert f"error: --viz '{spec}': {problem}" in result.output


def test_serve_finds_rerun_beside_the_interpreter_off_path(monkeypatch, port):
    monkeypatch.setenv("PATH", "/nonexistent")
    viewer = Viewer(parse_viz(f"serve:{port}"), Config().viz)
    try:
        assert _listening_addresses(port)
    finally:
        viewer.close()


def test_serve_without_rerun_is_one_error_line(monkeypatch, tmp_path, drive, port):
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.setattr(sys, "executable", str(tmp_path / "python"))
    args = ["stream", f"kitti:{drive}", "--no-learn", "--viz", f"serve:{port}"]
    result = runner.invoke(app, args)
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert "error: --viz serve needs the `rerun` command" in result.output


def test_serve_refuses_a_port_in_use(port):
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", port))
        taken.listen()
        with pytest.raises(ValueError, match=f"port {port} .* already in use"):
            Viewer(parse_viz(f"serve:{port}"), Config().viz)


def test_default_preset_matches_the_models():
    assert load_config(REPO / "configs" / "default.yaml") == Config()


def test_overrides_are_validated_and_name_the_key(tmp_path):
    cfg = load_config(None, ["odometry.max_range=50", "viz.max_points=10"])
    assert cfg.odometry.max_range == 50 and cfg.viz.max_points == 10
    with pytest.raises(ConfigError, match="odometry.max_range"):
        load_config(None, ["odometry.max_range=-1"])
    with pytest.raises(ConfigError, match="nosuch: unknown key"):
        load_config(None, ["nosuch.key=1"])
    bad = tmp_path / "bad.yaml"
    bad.write_text("odometry:\n  deskw: true\n")
    with pytest.raises(ConfigError, match="bad.yaml.*odometry.deskw: unknown key"):
        load_config(bad)
