"""What a careful user hits (issue 13): bad calibration, a drive without scans, a corrupt
first image, cut scans, scans of zeros, odometry jumps, a run folder given twice, foreign
checkpoints and error lines after progress bars."""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import typer
from tqdm import tqdm
from typer.testing import CliRunner

from online_trav.cli import app, user_errors
from online_trav.config import load_config
from online_trav.frames import Calibration
from online_trav.labeling import Labeler
from online_trav.labeling import run as label_run
from online_trav.learning.checkpoint import load_checkpoint
from online_trav.sources import FrameError, SourceError, open_source

sys.path.insert(0, str(Path(__file__).parent))
from test_labeling import pose, toy_frame, toy_scan  # noqa: E402

runner = CliRunner()


def _set_line(path: Path, key: str, line: str) -> None:
    """Replace the ``key:`` line of a KITTI calibration file."""
    lines = path.read_text().splitlines()
    path.write_text("\n".join(line if x.startswith(f"{key}:") else x for x in lines) + "\n")


# --- 3: calibration ---------------------------------------------------------------------


@pytest.mark.parametrize(
    "name, key, line, problem",
    [
        (
            "calib_cam_to_cam.txt",
            "P_rect_02",
            "P_rect_02: nan 0 16 0 0 50 12 0 0 0 1 0",
            "non-finite",
        ),
        ("calib_cam_to_cam.txt", "P_rect_02", "P_rect_02: 0 0 16 0 0 50 12 0 0 0 1 0", "focal"),
        ("calib_cam_to_cam.txt", "R_rect_00", "R_rect_00: 1 0 0 0 1 0 0 0 0", "not a rotation"),
        ("calib_velo_to_cam.txt", "R", "R: 0 -1 0 0 0 -1 -1 0 0", "not a rotation"),
        ("calib_velo_to_cam.txt", "T", "T: 0 inf 0", "non-finite"),
    ],
)
def test_degenerate_calibration_is_an_error_naming_file_and_key(drive, name, key, line, problem):
    _set_line(drive.parent / name, key, line)
    with pytest.raises(SourceError, match=f"{name}: {key} .*{problem}"):
        open_source(f"kitti:{drive}")
    result = runner.invoke(app, ["info", f"kitti:{drive}", "--json"])
    assert result.exit_code == 2 and "NaN" not in result.stdout
    assert f"error: {drive.parent / name}: {key}" in result.output


def test_calibration_refuses_what_cannot_project():
    good = dict(K=np.diag([50.0, 50.0, 1.0]), T_cam_lidar=np.eye(4), image_size=(24, 32))
    Calibration(**good)
    for field, value, problem in [
        ("K", np.diag([np.nan, 50.0, 1.0]), "K has non-finite"),
        ("K", np.diag([50.0, 0.0, 1.0]), "focal lengths"),
        ("T_cam_lidar", np.diag([1.0, 1.0, 0.0, 1.0]), "not a rotation"),
        ("image_size", (0, 32), "image size"),
    ]:
        with pytest.raises(ValueError, match=problem):
            Calibration(**{**good, field: value})


# --- 4, 5: drive layout -----------------------------------------------------------------


def test_drive_without_scans_warns_and_says_corridor(drive, tmp_path, caplog):
    assert open_source(f"kitti:{drive}").info()["labeler"] == "lidar"
    for scan in (drive / "velodyne_points" / "data").iterdir():
        scan.unlink()
    (drive / "velodyne_points" / "data").rmdir()
    with caplog.at_level(logging.WARNING):
        source = open_source(f"kitti:{drive}")
    assert any("velodyne_points" in r.message and "corridor" in r.message for r in caplog.records)
    info = json.loads(runner.invoke(app, ["info", f"kitti:{drive}", "--json"]).stdout)
    assert info["labeler"] == "corridor" and info["has_lidar"] is False
    result = runner.invoke(app, ["label", f"kitti:{drive}", "--out", str(tmp_path / "labels")])
    assert result.exit_code == 0, result.output
    summary = json.loads((tmp_path / "labels" / "summary.json").read_text())
    assert summary["labeler"] == "corridor" == source.labeler


def test_corrupt_first_image_is_a_skipped_frame(drive):
    first = drive / "image_02" / "data" / "0000000000.png"
    first.write_bytes(b"\x89PNG\r\n\x1a\n" + b"garbage" * 10)
    source = open_source(f"kitti:{drive}")
    assert source.calibration.image_size == (24, 32)
    assert [f.index for f in source] == [1, 2, 3, 4]
    assert source.skipped.count == 1 and first.name in source.skipped.reasons[0]
    for image in (drive / "image_02" / "data").iterdir():
        image.write_bytes(b"not a png")
    with pytest.raises(SourceError, match="none of its 5 images is readable"):
        open_source(f"kitti:{drive}")


# --- 6 and scans of zeros ---------------------------------------------------------------


@pytest.mark.parametrize("extra_bytes", [1, 2, 3])
def test_scan_with_a_cut_point_is_a_skipped_frame(drive, extra_bytes):
    path = drive / "velodyne_points" / "data" / "0000000002.bin"
    path.write_bytes(path.read_bytes()[: 99 * 16 + extra_bytes])  # 99 points and a piece
    with pytest.raises(FrameError, match=f"{path.name}: {99 * 16 + extra_bytes} bytes .*16-byte"):
        open_source(f"kitti:{drive}").read(2)
    source = open_source(f"kitti:{drive}")
    assert [f.index for f in source] == [0, 1, 3, 4] and source.skipped.count == 1


def test_scan_of_zeros_is_a_skipped_frame(drive, caplog):
    path = drive / "velodyne_points" / "data" / "0000000003.bin"
    np.zeros((100, 4), np.float32).tofile(path)
    source = open_source(f"kitti:{drive}")
    with caplog.at_level(logging.WARNING):
        assert [f.index for f in source] == [0, 1, 2, 4]
    assert "100 at the origin" in source.skipped.reasons[3]
    assert any(path.name in r.message for r in caplog.records)


# --- 8: odometry jumps ------------------------------------------------------------------


def test_frames_whose_future_holds_an_odometry_jump_get_no_label():
    labeler = Labeler(load_config(None, ["labeling.horizon=5"]))
    scan = toy_scan()
    out = []
    for i in range(20):  # 10 m/s along x, and a jump of 100 m at frame 8
        out += labeler.push(toy_frame(i, scan=scan), pose(i + (100.0 if i >= 8 else 0.0)))
    out += labeler.flush()
    assert [lf.frame.index for lf in out] == list(range(20))
    broken = [
        lf.frame.index for lf in out if "odometry jump at frame 8" in (lf.info["reason"] or "")
    ]
    assert broken == [3, 4, 5, 6, 7, 8] and labeler.unlabeled_around_jumps == 6
    assert all(out[i].info["positive_pixels"] == 0 for i in broken)
    assert out[2].info["positive_pixels"] > 0 and out[9].info["positive_pixels"] > 0


class JumpingOdometry:
    """Odometry stand-in: 5 m/s along x, then 100 m off at frame 3."""

    def __init__(self, settings) -> None:
        self.jumps = 1

    def update(self, frame) -> np.ndarray:
        return pose(0.5 * frame.index + (100.0 if frame.index >= 3 else 0.0))


def test_label_summary_counts_the_frames_left_unlabeled_around_a_jump(drive, tmp_path, monkeypatch):
    monkeypatch.setattr(label_run, "Odometry", JumpingOdometry)
    config = load_config(None, ["labeling.horizon=2"])
    summary = label_run.label_source(open_source(f"kitti:{drive}"), config, tmp_path)
    assert summary["unlabeled_around_jumps"] == 3 and summary["labeler"] == "lidar"


# --- 9: a run folder given twice --------------------------------------------------------


def test_stream_refuses_an_out_folder_that_holds_a_run(drive, tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "replay.db").write_bytes(b"an earlier run")
    result = runner.invoke(app, ["stream", f"kitti:{drive}", "--no-learn", "--out", str(run)])
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert (
        f"--out {run} already holds a stream run" in result.output
        and f"--resume {run}" in result.output
    )
    assert (run / "replay.db").read_bytes() == b"an earlier run"
    assert not (run / "summary.json").exists()


# --- 10: checkpoints load weights only --------------------------------------------------


class Payload:
    """A pickled object: loading it would run code of the file's choosing."""


@pytest.mark.parametrize("make", ["text", "object", "cut"])
def test_a_foreign_checkpoint_is_one_error_line(make, drive, tmp_path):
    path = tmp_path / "model.pt"
    if make == "text":
        path = Path(__file__).parents[1] / "README.md"
    else:
        torch.save({"format": 1, "model": Payload()}, path)
        if make == "cut":
            path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(ValueError, match=f"checkpoint {path} is not a readable torch checkpoint"):
        load_checkpoint(path)
    result = runner.invoke(app, ["eval", f"kitti:{drive}", "--model", str(path)])
    assert result.exit_code == 2 and "Traceback" not in result.output
    # the checkpoint is read before the frames: no progress bar before the error line
    assert result.output.startswith(f"error: checkpoint {path} is not a readable")


# --- 11: error lines after progress bars ------------------------------------------------


def test_error_line_starts_a_line_after_a_progress_bar():
    demo = typer.Typer()

    @demo.command()
    @user_errors
    def fail() -> None:
        bar = tqdm(total=4, desc="frames")  # a bar being iterated closes as the loop unwinds
        bar.update(2)
        raise ValueError("frame 2 is bad")

    result = runner.invoke(demo, [])
    assert result.exit_code == 2
    assert "\nerror: frame 2 is bad" in result.output and "frames" in result.output


# --- the prequential plot ---------------------------------------------------------------


def _legend(fig) -> list[str]:
    return [text.get_text() for text in fig.axes[0].get_legend().get_texts()]


def test_prequential_plot_labels_the_target_and_marks_where_training_starts():
    from online_trav.eval.prequential import Prequential

    prequential = Prequential(load_config(None, []))
    gt = np.zeros((8, 8), np.uint8)
    gt[4:] = 1
    for index, version in enumerate([0, 0, 0, 1, 1, 2]):
        prequential.add(index, None, np.linspace(0, 1, 64).reshape(8, 8), gt, version)
    inferred = _legend(prequential.figure())
    assert "recovery target (AUROC 0.9)" in inferred
    assert "first trained weights (frame 3)" in inferred
    assert "training starts (frame 2)" in _legend(prequential.figure(training_start=2))
