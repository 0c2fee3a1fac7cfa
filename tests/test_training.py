"""Label sets, corridor labels, the offline trainer (checkpoints, resume, budget, DDP) and
evaluation, on a toy world with a tiny model so that everything runs on two cores."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from online_trav.config import Config, CorridorConfig
from online_trav.eval.evaluate import evaluate_model
from online_trav.frames import IGNORE, Calibration, Frame
from online_trav.labeling.corridor import assumed_intrinsics, corridor_mask, label_frame
from online_trav.labelset import LabelSet, LabelSetDataset
from online_trav.learning.checkpoint import ADDED_SETTINGS, load_model, save_checkpoint
from online_trav.learning.offline import train_offline
from online_trav.model import TravModel
from online_trav.model.preprocess import to_working_size
from online_trav.online.session import Session

sys.path.insert(0, str(Path(__file__).parent))
from toy_world import TINY_MODEL, toy_frame, toy_labelset  # noqa: E402

torch.set_num_threads(1)

TINY = {
    "model": TINY_MODEL,
    "augment": {"crop_size": 32},
    "train": {"epochs": 1, "batch_size": 2, "max_minutes": None},
}
OVERRIDES = [f"{s}.{k}={v}" for s in ("model", "augment") for k, v in TINY[s].items()]
OVERRIDES += ["train.epochs=1", "train.batch_size=2", "train.threads=1"]


def tiny_config(**train) -> Config:
    return Config.model_validate({**TINY, "train": {**TINY["train"], **train}})


@pytest.fixture(scope="module")
def labels(tmp_path_factory) -> Path:
    return toy_labelset(tmp_path_factory.mktemp("toy") / "labels", count=4, seed=0)


def test_labelset_round_trip(labels):
    rng = np.random.default_rng(0)
    first = toy_frame(0, rng)
    ls = LabelSet(labels)
    assert len(ls) == 4 and ls.names[0] == "000000"
    assert np.array_equal(ls.image(0), first.frame.image)
    assert np.array_equal(ls.label(0), first.pu_mask)
    assert np.array_equal(ls.gt(0), first.frame.gt_mask)
    assert np.array_equal(ls.poses["000003"], np.eye(4))
    frame = ls.frame(1)
    assert frame.index == 1 and frame.time == pytest.approx(0.1)
    summary = json.loads((labels / "summary.json").read_text())
    assert summary["count"] == 4 and summary["source"] == "toy"
    assert 0 < summary["per_frame"][0]["positive_fraction"] < 1
    image, mask = LabelSetDataset(labels, tiny_config().model)[0]
    assert image.shape == (3, 32, 40) and mask.shape == (32, 40)
    assert set(mask.unique().tolist()) <= {0, 1, IGNORE}


def test_labelset_errors_name_the_folder(tmp_path):
    with pytest.raises(FileNotFoundError, match=str(tmp_path)):
        LabelSet(tmp_path)


def test_corridor_lies_in_front_below_the_horizon():
    cfg = CorridorConfig()
    h, w = 120, 160
    mask = corridor_mask(h, w, cfg, assumed_intrinsics(h, w, cfg))
    rows, cols = np.nonzero(mask)
    assert mask.sum() > 0 and set(np.unique(mask)) == {0, 1}
    assert rows.min() > cfg.horizon_fraction * h  # ground only, never the sky
    assert abs(cols.mean() - w / 2) < 2  # centred ahead
    lower = CorridorConfig(pitch_deg=5.0)
    pitched = corridor_mask(h, w, lower, assumed_intrinsics(h, w, lower))
    assert np.nonzero(pitched)[0].min() < rows.min()  # looking down raises the strip
    K = np.array([[100.0, 0, 80], [0, 100, 30], [0, 0, 1]])
    image = np.zeros((h, w, 3), np.uint8)
    calib = Calibration(K, np.eye(4), (h, w))
    labeled = label_frame(Frame(0, 0.0, image, calibration=calib), cfg)
    assert np.nonzero(labeled.pu_mask)[0].min() > 30 and labeled.info["calibrated"]


def test_checkpoint_round_trips_to_identical_scores(tmp_path):
    config = tiny_config()
    torch.manual_seed(0)
    model = TravModel(config.model).eval()
    image = toy_frame(0, np.random.default_rng(1)).frame.image
    save_checkpoint(tmp_path / "c.pt", model.state_dict(), config, step=7, epoch=1)
    loaded, loaded_config = load_model(tmp_path / "c.pt")
    assert loaded_config == config
    assert torch.equal(model.score(image), loaded.score(image))


@pytest.mark.parametrize(
    "key, old, check",
    [
        ("width", 1.0, lambda old, new: old.backbone.out_channels == new.backbone.out_channels),
        ("readout", "centre", lambda old, new: new.bank is None),
        ("local_weight", 0.0, lambda old, new: new.local is None),
    ],
)
def test_a_checkpoint_from_before_a_setting_keeps_the_value_it_was_made_with(
    tmp_path, key, old, check
):
    assert ADDED_SETTINGS[("model", key)] == old != getattr(Config().model, key)
    config = Config.model_validate({**TINY, "model": {**TINY["model"], key: old}})
    model = TravModel(config.model).eval()
    save_checkpoint(tmp_path / "old.pt", model.state_dict(), config)
    payload = torch.load(tmp_path / "old.pt", weights_only=True)
    del payload["config"]["model"][key]  # as written before the setting existed
    torch.save(payload, tmp_path / "old.pt")
    loaded, loaded_config = load_model(tmp_path / "old.pt")
    assert getattr(loaded_config.model, key) == old
    assert check(model, loaded)


def test_offline_training_ends_with_the_label_sets_positives_in_the_bank(labels, tmp_path):
    result = train_offline(labels, tiny_config(), tmp_path / "ours")
    model, _ = load_model(result["checkpoint"])
    positives = sum(int((m == 1).sum()) for _, m in LabelSetDataset(labels, model.cfg))
    assert positives > 0 and 0 < model.bank.positives.filled
    assert int(model.bank.positives.pushed) <= positives  # cells of frames, not of views
    supervised = train_offline(labels, tiny_config(), tmp_path / "sup", supervised=True)
    model, _ = load_model(supervised["checkpoint"])
    assert model.bank.positives.filled == 0  # its trained p is its score
    assert model.local is None  # not a local branch that cross-entropy on p never trained


def test_corridor_label_sets_train_without_the_ranking(tmp_path, caplog):
    """Corridor labels are a fixed place in the picture: a set of them (told by its frames
    where its summary does not say) trains with the within-row ranking off, and says so."""
    from online_trav.labelset import write_labelset

    rng = np.random.default_rng(0)
    frames = [toy_frame(i, rng).frame for i in range(2)]
    write_labelset(tmp_path / "corridor", (label_frame(f, Config().corridor) for f in frames))
    assert LabelSet(tmp_path / "corridor").labeler == "corridor"
    assert tiny_config().model.row_rank_weight > 0
    result = train_offline(tmp_path / "corridor", tiny_config(), tmp_path / "run")
    model, _ = load_model(result["checkpoint"])
    assert model.cfg.row_rank_weight == 0 and result["last_epoch_losses"]["rank"] == 0
    assert any("corridor labels" in r.message for r in caplog.records)


def test_train_resume_and_evaluate(labels, tmp_path):
    first = train_offline(labels, tiny_config(), tmp_path)
    assert first["epochs_done"] == 1 and first["steps"] == 2 and first["stopped_by"] == "epochs"
    assert all(np.isfinite(v) for v in first["last_epoch_losses"].values())
    again = train_offline(labels, tiny_config(epochs=2), tmp_path, resume=True)
    assert again["epochs_done"] == 2 and again["steps"] == 4
    frames = list(LabelSet(labels).frames())
    frames[0].condition, frames[1].condition = "dusk", "dusk"
    result = evaluate_model(again["checkpoint"], frames, tiny_config())
    for key in ("auroc", "maxf", "ap", "pre", "rec", "fpr", "fnr", "threshold"):
        assert 0 <= result[key] <= 1 and 0 <= result["reference"][key] <= 1
    assert result["frames"] == 4 and set(result["conditions"]) == {"dusk"}
    assert result["conditions"]["dusk"]["pixels"] < result["pixels"]
    for level in (result, result["conditions"]["dusk"]):
        assert 0 <= level["within_row_auroc"] <= 1 and level["reference"]["within_row_auroc"] == 0.5


def test_supervised_bound_trains_on_the_gt_masks_and_eval_scores_it_beside(labels, tmp_path):
    config = tiny_config()
    data = LabelSetDataset(labels, config.model, ground_truth=True)
    _, target = data[0]
    ls, m = LabelSet(labels), config.model
    gt = to_working_size(ls.image(0), ls.gt(0), m.image_height, m.output_stride)[1]
    assert np.array_equal(target.numpy(), gt)  # not the PU label
    first = train_offline(labels, config, tmp_path / "sup", supervised=True)
    assert first["supervised"] and set(first["last_epoch_losses"]) == {"bce"}
    again = train_offline(labels, tiny_config(epochs=6), tmp_path / "sup", resume=True,
                          supervised=True)
    assert again["last_epoch_losses"]["bce"] < first["last_epoch_losses"]["bce"]
    with pytest.raises(ValueError, match="supervised run"):
        train_offline(labels, tiny_config(epochs=7), tmp_path / "sup", resume=True)
    ours = train_offline(labels, config, tmp_path / "ours")
    frames = list(LabelSet(labels).frames())
    frames[0].condition = "dusk"
    result = evaluate_model(ours["checkpoint"], frames, config, reference=again["checkpoint"])
    bound = result["reference_model"]
    assert bound["checkpoint"] == again["checkpoint"] and bound["pixels"] == result["pixels"]
    alone = evaluate_model(again["checkpoint"], frames, config)
    assert bound["auroc"] == pytest.approx(alone["auroc"])
    assert bound["within_row_auroc"] == pytest.approx(alone["within_row_auroc"])
    assert result["conditions"]["dusk"]["reference_model"]["pixels"] < result["pixels"]


def test_supervised_training_needs_ground_truth(labels, tmp_path):
    bare = tmp_path / "bare"
    toy_labelset(bare, count=2, seed=3)
    for gt in (bare / "gt").glob("*.png"):
        gt.unlink()
    with pytest.raises(FileNotFoundError, match="no ground truth"):
        train_offline(bare, tiny_config(), tmp_path / "run", supervised=True)


def test_autoencoder_baseline_learns_to_reconstruct_the_ground_it_drove_on(labels, tmp_path):
    config = Config.model_validate(
        {**TINY, "model": {**TINY["model"], "method": "autoencoder"},
         "train": {**TINY["train"], "epochs": 1}}
    )
    first = train_offline(labels, config, tmp_path / "ae")
    assert set(first["last_epoch_losses"]) == {"recon"}
    config.train.epochs = 8
    again = train_offline(labels, config, tmp_path / "ae", resume=True)
    assert again["last_epoch_losses"]["recon"] < first["last_epoch_losses"]["recon"]
    model, made_with = load_model(again["checkpoint"])
    assert made_with.model.method == "autoencoder" and float(model.error_scale) != 1.0
    assert not hasattr(model, "flow")  # the baseline has no heads of the paper's model
    score = model.score(LabelSet(labels).image(0))
    assert score.shape == (1, 48, 64) and 0 <= float(score.min()) <= float(score.max()) <= 1
    result = evaluate_model(again["checkpoint"], list(LabelSet(labels).frames()), config)
    assert 0 <= result["auroc"] <= 1
    with pytest.raises(ValueError, match="leave model.method at ours"):
        train_offline(labels, config, tmp_path / "ae-sup", supervised=True)
    with pytest.raises(ValueError, match="offline baseline"):  # online learning is ours only
        Session(config, tmp_path / "stream")


def test_budget_ends_with_a_checkpoint(labels, tmp_path):
    summary = train_offline(labels, tiny_config(epochs=50, max_minutes=1e-6), tmp_path)
    assert summary["stopped_by"] == "budget" and summary["steps"] == 1
    assert Path(summary["checkpoint"]).is_file()
    with pytest.raises(FileNotFoundError, match="resume"):
        train_offline(labels, tiny_config(), tmp_path / "empty", resume=True)


def test_ddp_two_processes_gloo(labels, tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    cmd = [
        sys.executable,
        "-m",
        "torch.distributed.run",
        "--standalone",
        "--nproc_per_node=2",
        "-m",
        "online_trav.learning.offline",
        "--labels",
        str(labels),
        "--out",
        str(tmp_path),
    ]
    for o in OVERRIDES:
        cmd += ["--set", o]
    # own session, so that a hang kills torchrun's workers too, not just torchrun
    proc = subprocess.Popen(
        cmd,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )
    try:
        _, stderr = proc.communicate(timeout=180)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.communicate()
        raise
    assert proc.returncode == 0, stderr[-2000:]
    summary = json.loads((tmp_path / "train_summary.json").read_text())
    # 4 frames over 2 processes with 2 images each: one step per epoch
    assert summary["processes"] == 2 and summary["steps"] == 1
    load_model(tmp_path / "checkpoint.pt")


def test_cli_train_and_eval(labels, tmp_path):
    from typer.testing import CliRunner

    from online_trav.cli import app

    sets = [a for o in OVERRIDES for a in ("--set", o)]
    run = CliRunner().invoke(app, ["train", "--labels", str(labels), "--out", str(tmp_path), *sets])
    assert run.exit_code == 0, run.output
    assert json.loads((tmp_path / "summary.json").read_text())["steps"] == 2
    source = f"folder:{labels}?images=images&masks=gt"
    gt_codes = ["--set", "sources.folder.traversable_classes=[1]"]
    gt_codes += ["--set", "sources.folder.ignore_classes=[255]"]
    ckpt = str(tmp_path / "checkpoint.pt")
    evaluation = tmp_path / "eval"  # not the training run: its summary is the run's own
    ev = CliRunner().invoke(
        app, ["eval", source, "--model", ckpt, "--out", str(evaluation), *gt_codes]
    )
    assert ev.exit_code == 0, ev.output
    result = json.loads((evaluation / "summary.json").read_text())
    assert result["frames"] == 4 and 0 <= result["auroc"] <= 1 and "reference" in result
    missing = CliRunner().invoke(app, ["eval", source, "--model", str(tmp_path / "no.pt")])
    assert missing.exit_code == 2 and "no.pt" in missing.output


def _toy_run(root: Path, name: str, **model) -> tuple[float, float]:
    """Train a tiny model on the toy world; (AUROC, mean p on ground - mean p off it)."""
    from online_trav.eval.metrics import exact_metrics

    config = Config.model_validate(
        {**TINY, "model": {**TINY["model"], **model}, "train": {"epochs": 15, "batch_size": 4}}
    )
    summary = train_offline(root / "train", config, root / name)
    net, _ = load_model(summary["checkpoint"])
    test = LabelSet(root / "test")
    scores = np.stack([net.score(test.image(i))[0].numpy() for i in range(len(test))])
    gt = np.stack([test.gt(i) for i in range(len(test))])
    contrast = scores[gt == 1].mean() - scores[gt == 0].mean()
    return exact_metrics(scores, gt)["auroc"], float(contrast)


def test_flow_beats_the_mlp_ablation(tmp_path):
    """The paper's ablation 'MLP instead of flow', on the paper's objective: without the
    flow's volume term the head maps every pixel close to C_p, so its scores barely separate
    ground from obstacles (the default's within-row ranking would separate them anyway)."""
    toy_labelset(tmp_path / "train", count=8, seed=0)
    toy_labelset(tmp_path / "test", count=4, seed=1)
    flow_auroc, flow_contrast = _toy_run(tmp_path, "flow", row_rank_weight=0.0, local_weight=0.0)
    mlp_auroc, mlp_contrast = _toy_run(
        tmp_path, "mlp", flow="mlp", row_rank_weight=0.0, local_weight=0.0
    )
    figures = (
        f"flow {flow_auroc:.3f} / {flow_contrast:.3f}, mlp {mlp_auroc:.3f} / {mlp_contrast:.3f}"
    )
    assert flow_auroc > mlp_auroc + 0.05, figures
    assert flow_contrast > 3 * mlp_contrast, figures
