"""What a careful user still hit (issue 35, faults 4 and 6 to 22): empty frame ranges,
a full disk under a label set, checkpoints with NaN weights, truncated checkpoints and
run files, unknown source keys, mixed image folders, an empty source, a serve host that
is no address, and the ROS 2 node's names and endpoints. Each is one ``error:`` line
naming the file or option and what to do, exit code 2, and no folder left behind."""

from __future__ import annotations

import json
import pathlib
import pickle
import shutil
import sys
import warnings
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from online_trav.cli import app
from online_trav.cli.app import check_viz
from online_trav.files import replaced
from online_trav.learning.checkpoint import load_checkpoint, load_model
from online_trav.online.run_folder import CHECKPOINT_NAME, MODEL_NAME
from online_trav.sources import open_source

sys.path.insert(0, str(Path(__file__).parent))
from test_online import SOURCE, TINY  # noqa: E402

runner = CliRunner()
SETS = [a for s in TINY for a in ("--set", s)]


def _one_error(result, *expected: str) -> str:
    """The command's one error line, holding every ``expected`` part."""
    assert result.exit_code == 2, result.output
    assert "Traceback" not in result.output
    errors = [x for x in result.output.splitlines() if x.startswith("error: ")]
    assert len(errors) == 1, result.output
    for part in expected:
        assert part in errors[0], errors[0]
    return errors[0]


# --- 4: an empty or inverted frame range, refused before any folder ---------------------


@pytest.mark.parametrize("command", ["stream", "label"])
def test_a_start_past_the_end_is_refused_before_any_folder(drive, tmp_path, command):
    out = tmp_path / "out"
    result = runner.invoke(app, [command, f"kitti:{drive}", "--start", "100", "--out", str(out)])
    _one_error(result, "--start 100 is past its last frame (5 frames")
    assert not out.exists()


def test_an_empty_range_is_refused():
    result = runner.invoke(app, ["info", "synthetic:unpaved", "--start", "5", "--stop", "5"])
    _one_error(result, "--stop (5) must be above --start (5)")


# --- 6: a full disk under a label set ----------------------------------------------------


def test_a_label_set_on_a_full_disk_names_the_file_and_is_removed(tmp_path, monkeypatch):
    labels = tmp_path / "L"
    write_text = pathlib.Path.write_text

    def full(self, text, *args, **kwargs):
        if self.parent == labels and self.name.endswith(".tmp"):
            raise OSError(28, "No space left on device")  # as a write names no file
        return write_text(self, text, *args, **kwargs)

    monkeypatch.setattr(pathlib.Path, "write_text", full)
    result = runner.invoke(app, ["label", SOURCE, "--stop", "10", "--out", str(labels), *SETS])
    _one_error(result, f"{labels / 'poses.txt'}: No space left on device")
    assert not labels.exists()  # the set it had begun, and the folder made for it


def test_an_atomic_write_names_its_file_when_the_error_does_not(tmp_path):
    with pytest.raises(OSError) as err, replaced(tmp_path / "x.json"):
        raise OSError(28, "No space left on device")
    assert err.value.filename == str(tmp_path / "x.json") and err.value.errno == 28


# --- 7 to 11: every loaded model is checked ---------------------------------------------


@pytest.fixture(scope="module")
def broken(tmp_path_factory, tiny_run) -> dict[str, Path]:
    """A checkpoint of NaN weights, a truncated one, and a plain pickle."""
    root = tmp_path_factory.mktemp("broken")
    payload = torch.load(tiny_run / CHECKPOINT_NAME, weights_only=True)
    for weights in (payload["model"], payload["average"]["model"]):
        for tensor in weights.values():
            if tensor.is_floating_point():
                tensor.fill_(float("nan"))
    torch.save(payload, root / "nan.pt")
    (root / "cut.pt").write_bytes((tiny_run / CHECKPOINT_NAME).read_bytes()[:5000])
    (root / "plain.pkl").write_bytes(pickle.dumps({"a": 1}))
    return {"nan": root / "nan.pt", "cut": root / "cut.pt", "plain": root / "plain.pkl"}


def test_nan_weights_are_refused_at_init_and_in_eval(broken, tmp_path):
    nan = broken["nan"]
    out = tmp_path / "N"
    stream = ["stream", SOURCE, "--stop", "20", "--init", str(nan), "--out", str(out), *SETS]
    _one_error(runner.invoke(app, stream), f"checkpoint {nan}:", "weights are not finite")
    assert not out.exists()
    result = runner.invoke(app, ["eval", SOURCE, "--stop", "12", "--model", str(nan), *SETS])
    _one_error(result, f"checkpoint {nan}:", "not finite")
    with pytest.raises(ValueError, match="not finite"):  # what a report's cells load with
        load_model(nan)


def test_a_truncated_checkpoint_names_the_file_and_what_to_do(broken, tmp_path):
    cut = broken["cut"]
    expected = (f"checkpoint {cut} is not a readable torch checkpoint", "truncated", "give a")
    result = runner.invoke(app, ["eval", SOURCE, "--stop", "2", "--model", str(cut), *SETS])
    _one_error(result, *expected)
    init = ["stream", SOURCE, "--stop", "2", "--init", str(cut), "--out", str(tmp_path / "r")]
    _one_error(runner.invoke(app, [*init, *SETS]), *expected)


@pytest.mark.parametrize("damage", ["nan", "cut"])
def test_a_resumed_run_with_a_broken_checkpoint_says_to_restore_or_remove_it(
    broken, tiny_run, tmp_path, damage
):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    shutil.copy(broken[damage], run / CHECKPOINT_NAME)
    result = runner.invoke(app, ["stream", SOURCE, "--stop", "8", "--resume", str(run), *SETS])
    _one_error(result, f"checkpoint {run / CHECKPOINT_NAME}", "restore it, or remove it")


@pytest.mark.parametrize(
    "change, key", [({"feature_dim": -5}, "model.feature_dim: Input should be"),
                    ({"bogus": 1}, "model.bogus: unknown key")],
)
def test_a_bad_model_json_names_the_file_and_the_key(tiny_run, tmp_path, change, key):
    run = tmp_path / "run"
    shutil.copytree(tiny_run, run)
    (run / CHECKPOINT_NAME).unlink()  # a run killed before its first checkpoint
    model = json.loads((run / MODEL_NAME).read_text())
    (run / MODEL_NAME).write_text(json.dumps({**model, **change}))
    result = runner.invoke(app, ["stream", SOURCE, "--stop", "8", "--resume", str(run), *SETS])
    _one_error(result, f"invalid configuration ({run / MODEL_NAME}): {key}", "restore or fix")


def test_a_folder_given_as_model_or_config_is_named_a_folder(tiny_run):
    result = runner.invoke(app, ["eval", SOURCE, "--stop", "2", "--model", str(tiny_run)])
    _one_error(result, f"checkpoint {tiny_run} is a folder", CHECKPOINT_NAME)
    result = runner.invoke(app, ["info", SOURCE, "--config", str(tiny_run)])
    _one_error(result, f"config file {tiny_run} is a folder")


def test_a_plain_pickle_is_refused_without_torch_warnings(broken):
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        with pytest.raises(ValueError, match="is not a readable torch checkpoint"):
            load_checkpoint(broken["plain"])
    assert not [w for w in caught if issubclass(w.category, UserWarning)]


# --- 12 to 15: sources and options ------------------------------------------------------


@pytest.mark.parametrize(
    "spec, expected",
    [
        ("kitti:{drive}?rat=5", "unknown key 'rat'; known: rate"),
        ("kitti:{drive}?bogus=1", "unknown key 'bogus'; known: rate"),
        ("folder:{drive}?image=x", "unknown key 'image'; known: images, masks, rate"),
        ("rellis:{drive}?rate=2", "rellis: takes no key"),
        ("synthetic:unpaved?sed=3", "unknown key 'sed'; known: seed"),
        ("synthetic:unpaved?seed=1&seed=2", "key seed given more than once"),
        ("", "source '' is empty"),
    ],
)
def test_source_keys_are_checked_and_an_empty_source_refused(drive, spec, expected):
    spec = spec.format(drive=drive)
    _one_error(runner.invoke(app, ["info", spec]), expected)


def test_a_folder_of_mixed_images_skips_the_odd_ones_as_kitti_does(tmp_path, caplog):
    rng = np.random.default_rng(0)
    shapes = [(48, 64, 3)] * 4 + [(24, 32, 3), (48, 64), (48, 64, 4)]  # size, gray, RGBA
    for i, shape in enumerate(shapes):
        cv2.imwrite(str(tmp_path / f"{i:02d}.png"), rng.integers(0, 255, shape, dtype=np.uint8))
    source = open_source(f"folder:{tmp_path}")
    frames = list(source)
    assert [f.index for f in frames] == [0, 1, 2, 3]
    assert source.skipped.count == 3 and source.image_size == (48, 64)
    reasons = list(source.skipped.reasons.values())
    assert "image is 32x24, 3 channels, the folder's first readable image is 64x48" in reasons[0]
    assert "64x48, 1 channel," in reasons[1] and "64x48, 4 channels," in reasons[2]


def test_a_serve_host_that_is_no_address_names_viz(tmp_path):
    result = runner.invoke(app, ["stream", SOURCE, "--stop", "2", "--no-learn", "--viz",
                                 "serve:999.9.9.9:80", "--out", str(tmp_path / "r"), *SETS])
    _one_error(result, "--viz 'serve:999.9.9.9:80': cannot serve on 999.9.9.9")
    assert not (tmp_path / "r").exists()


def test_a_recording_must_be_rrd_and_its_folders_are_made_as_outs_are(tmp_path):
    with pytest.raises(ValueError, match=r"--viz 'save:x.txt': a rerun recording is a \.rrd"):
        check_viz("save:x.txt")
    check_viz(f"save:{tmp_path / 'new' / 'dir' / 'x.rrd'}")  # made when the viewer opens


# --- 16 to 21: the ROS 2 node validates before it starts --------------------------------

ROS2 = ["ros2", "--set", "sources.rosbag.K=[[50,0,16],[0,50,12],[0,0,1]]"]


@pytest.mark.parametrize(
    "args, expected",
    [
        (["--image", "", "--points", "/p"], "--image '': not a ROS 2 topic name (is empty)"),
        (["--image", "/i", "--points", "//pts"], "--points '//pts': not a ROS 2 topic name"),
        (["--image", "/i", "--points", "/p", "--connect", "garbage"],
         "--connect 'garbage': not a Zenoh endpoint"),
        (["--image", "/i", "--points", "/p", "--connect", "tcp/localhost:99999"],
         "port of 1 to 65535"),
        (["--image", "/i", "--points", "/p", "--connect", "tcp/localhost"], "HOST:PORT"),
        (["--image", "/ca m", "--points", "/p"], "--image '/ca m': not a ROS 2 topic name"),
        (["--image", "/i", "--points", "/p", "--domain-id", "-1"], "0 to 232"),
        (["--image", "/i", "--points", "/p", "--domain-id", "300"], "--domain-id 300"),
        (["--image", "/i", "--points", "/p", "--set", "ros2.listen=[tcp/x]"], "ros2.listen"),
    ],
)
def test_bad_ros2_names_and_endpoints_are_one_line_and_no_folder(tmp_path, args, expected):
    pytest.importorskip("zenoh")
    out = tmp_path / "run"
    result = runner.invoke(app, [*ROS2, *args, "--out", str(out)])
    _one_error(result, expected)
    assert not out.exists()


def test_a_bad_ros_domain_id_variable_is_named(tmp_path, monkeypatch):
    pytest.importorskip("zenoh")
    monkeypatch.setenv("ROS_DOMAIN_ID", "abc")
    result = runner.invoke(app, [*ROS2, "--image", "/i", "--points", "/p", "--out",
                                 str(tmp_path / "run")])
    _one_error(result, "$ROS_DOMAIN_ID='abc'")


def test_a_zenoh_error_at_run_time_is_one_line(tmp_path, monkeypatch):
    zenoh = pytest.importorskip("zenoh")
    from online_trav.ros2.participant import Participant

    def refused(*args, **kwargs):
        raise zenoh.ZError("Invalid Key Expr `a//b`: empty chunks are forbidden at /z/key.rs:7.")

    monkeypatch.setattr(Participant, "subscribe", refused)
    result = runner.invoke(app, [*ROS2, "--image", "/i", "--points", "/p", "--out",
                                 str(tmp_path / "run"), *SETS])
    line = _one_error(result, "error: ros2: Zenoh: Invalid Key Expr `a//b`")
    assert ".rs:" not in line
