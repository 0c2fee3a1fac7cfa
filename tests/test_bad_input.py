"""Bad input names the file and the problem; a stream skips the frame and counts it."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest
from typer.testing import CliRunner

from online_trav.cli import app
from online_trav.sources import FrameError, SourceError, open_source


def test_clean_drive_reads_with_calibration_from_the_date_folder(drive):
    source = open_source(f"kitti:{drive}")
    assert len(list(source)) == 5 and source.skipped.count == 0
    assert source.calibration.image_size == (24, 32)


def _break(drive, problem):
    data = drive / "image_02" / "data"
    scans = drive / "velodyne_points" / "data"
    if problem == "truncated":
        path = scans / "0000000002.bin"
        path.write_bytes(path.read_bytes()[:-6])
    elif problem == "corrupt_png":
        path = data / "0000000002.png"
        path.write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 10)
    elif problem == "nan_scan":
        path = scans / "0000000002.bin"
        np.full((100, 4), np.nan, np.float32).tofile(path)
    elif problem == "out_of_order":
        path = drive / "image_02" / "timestamps.txt"
        stamps = [
            "2011-01-01 10:00:00.000",
            "2011-01-01 10:00:00.100",
            "2011-01-01 10:00:00.050",
            "2011-01-01 10:00:00.300",
            "2011-01-01 10:00:00.400",
        ]
        path.write_text("\n".join(stamps) + "\n")
    return path


@pytest.mark.parametrize(
    "problem, message",
    [
        ("truncated", "not a whole number of 4-float"),
        ("corrupt_png", "not a readable image"),
        ("nan_scan", "no valid points"),
        ("out_of_order", "out of order"),
    ],
)
def test_bad_frame_is_named_or_skipped(drive, problem, message):
    path = _break(drive, problem)
    with pytest.raises(FrameError, match=message) as err:
        list(open_source(f"kitti:{drive}").frames(skip_bad=False))
    if problem != "out_of_order":
        assert path.name in str(err.value)
    source = open_source(f"kitti:{drive}")
    frames = list(source)
    assert [f.index for f in frames] == [0, 1, 3, 4]
    assert source.skipped.count == 1 and message in source.skipped.reasons[2]


def test_stream_reports_skipped_frames_in_its_summary(drive, tmp_path):
    _break(drive, "truncated")
    result = CliRunner().invoke(
        app, ["stream", f"kitti:{drive}", "--no-learn", "--out", str(tmp_path / "run")]
    )
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "run" / "summary.json").read_text())
    assert summary["frames"] == 4 and summary["skipped"] == 1
    assert "0000000002.bin" in summary["skipped_frames"]["2"]


def test_missing_calibration_file_is_named(drive):
    (drive.parent / "calib_velo_to_cam.txt").unlink()
    with pytest.raises(SourceError, match="calib_velo_to_cam.txt not found"):
        open_source(f"kitti:{drive}")


def test_partial_nan_points_are_dropped(drive):
    path = drive / "velodyne_points" / "data" / "0000000001.bin"
    scan = np.fromfile(path, np.float32).reshape(-1, 4)
    scan[:10] = np.nan
    scan.tofile(path)
    frame = open_source(f"kitti:{drive}").read(1)
    assert len(frame.scan) == 90 and np.isfinite(frame.scan).all()


def test_missing_timestamps_warn_once_and_use_the_configured_rate(drive, caplog):
    source = open_source(f"kitti:{drive}?rate=5")
    assert [f.time for f in source] == pytest.approx([0.0, 0.2, 0.4, 0.6, 0.8])
    assert sum("timestamps.txt" in r.message for r in caplog.records) == 1


def test_cli_errors_are_one_line_without_traceback(drive):
    runner = CliRunner()
    missing = runner.invoke(app, ["info", "kitti:/no/such/drive"])
    assert missing.exit_code == 2 and "does not exist" in missing.output
    assert "Traceback" not in missing.output
    unknown = runner.invoke(app, ["info", f"kitti:{drive}", "--set", "odometry.voxl_size=1"])
    assert unknown.exit_code == 2 and "odometry.voxl_size: unknown key" in unknown.output
    kind = runner.invoke(app, ["info", "lidar:/x"])
    assert kind.exit_code == 2 and "unknown kind 'lidar'" in kind.output


@pytest.mark.parametrize(
    "spec", ["kitti:~no_such_user_xyz/drive", "rosbag:~no_such_user_xyz/b?image=i&points=p"]
)
def test_a_home_that_cannot_be_expanded_is_one_error_line(spec, monkeypatch):
    """``~user`` naming no user, or ``~`` without HOME, raised RuntimeError from pathlib
    (found by the spec property test); it is a source error naming the spec."""
    monkeypatch.delenv("HOME", raising=False)
    result = CliRunner().invoke(app, ["info", spec])
    assert result.exit_code == 2, (result.output, result.exception)
    assert "cannot expand '~'" in result.output and "Traceback" not in result.output


def test_empty_image_folder_is_an_error(tmp_path):
    with pytest.raises(SourceError, match="holds no images"):
        open_source(f"folder:{tmp_path}")
    shutil.rmtree(tmp_path)
    with pytest.raises(SourceError, match="does not exist"):
        open_source(f"folder:{tmp_path}")
