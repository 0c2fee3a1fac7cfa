"""The command line on the KITTI drive, the rerun recording it writes, and the presets."""

from __future__ import annotations

import json
import shutil
import socket
import subprocess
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
