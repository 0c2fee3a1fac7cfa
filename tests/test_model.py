"""Model pieces: backbone names and strides, flow invertibility and log-det, Sinkhorn,
losses of every ablation, scoring, augmentations."""

from __future__ import annotations

import copy
import math
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from online_trav.config import AugmentConfig, ModelConfig
from online_trav.frames import IGNORE
from online_trav.model import TravModel, total_loss
from online_trav.model.augment import augment_views
from online_trav.model.backbone import ResNet, load_weights
from online_trav.model.fastflow import FastFlow
from online_trav.model.heads import CentreHead
from online_trav.model.inference import fold_batchnorm
from online_trav.model.local import LocalAppearance
from online_trav.model.loss import (
    cell_labels,
    location_rank_loss,
    nt_xent,
    per_dim_nll,
    realnvp_loss,
    row_rank_loss,
    sinkhorn,
)
from online_trav.model.preprocess import to_working_size
from online_trav.model.readout import BankReadout, CellBank

sys.path.insert(0, str(Path(__file__).parent))
from toy_world import TINY_MODEL  # noqa: E402

torch.set_num_threads(1)


def tiny_config(**changes) -> ModelConfig:
    return ModelConfig(**{**TINY_MODEL, "output_stride": 16, **changes})


# torchvision's own key counts (conv, 5 entries per BatchNorm, fc) and a sample of its names
TORCHVISION_KEYS = {"resnet18": 122, "resnet34": 218, "resnet50": 320}
SAMPLE_NAMES = [
    "conv1.weight",
    "bn1.running_var",
    "bn1.num_batches_tracked",
    "layer1.0.conv1.weight",
    "layer2.0.downsample.0.weight",
    "layer2.0.downsample.1.running_mean",
    "layer4.1.bn2.bias",
    "fc.weight",
    "fc.bias",
]


@pytest.mark.parametrize("arch", sorted(TORCHVISION_KEYS))
def test_backbone_has_torchvision_names(arch):
    state = ResNet(arch, 32).state_dict()
    assert len(state) == TORCHVISION_KEYS[arch]
    assert all(name in state for name in SAMPLE_NAMES)
    if arch == "resnet50":
        assert "layer3.5.conv3.weight" in state and state["fc.weight"].shape == (1000, 2048)


@pytest.mark.parametrize("stride", [8, 16, 32])
def test_output_stride_by_dilation(stride):
    net = ResNet("resnet18", stride).eval()
    with torch.no_grad():
        out = net(torch.randn(1, 3, 64, 96))
    assert out.shape == (1, 512, 64 // stride, 96 // stride)


def test_width_scales_every_stage_and_refuses_torchvision_files(tmp_path):
    net = ResNet("resnet18", 16, width=0.5).eval()
    assert net.conv1.out_channels == 32 and net.layer3[0].conv1.out_channels == 128
    with torch.no_grad():
        out = net(torch.randn(1, 3, 64, 96))
    assert out.shape == (1, net.out_channels, 4, 6) and net.out_channels == 256
    path = tmp_path / "resnet18.pth"
    torch.save(ResNet("resnet18", 16).state_dict(), path)
    with pytest.raises(ValueError, match="model.width 1"):
        load_weights(net, path)


def test_torchvision_state_dict_loads_strictly(tmp_path):
    donor = ResNet("resnet18", 32)
    for p in donor.parameters():
        p.data.normal_()
    state = donor.state_dict()
    state["fc.weight"] = torch.zeros(10, 512)  # a fine-tuned classifier is ignored
    state["fc.bias"] = torch.zeros(10)
    path = tmp_path / "resnet18.pth"
    torch.save(state, path)
    net = ResNet("resnet18", 16)
    load_weights(net, path)
    assert torch.equal(net.layer3[1].conv2.weight, donor.layer3[1].conv2.weight)
    del state["layer1.0.bn1.weight"]
    torch.save(state, path)
    with pytest.raises(ValueError, match="resnet18.pth.*layer1.0.bn1.weight"):
        load_weights(net, path)


def _randomised_flow(channels: int) -> FastFlow:
    flow = FastFlow(channels, blocks=8, hidden_ratio=1.0, clamp=2.0, seed=3).double()
    for p in flow.parameters():  # leave the identity initialisation
        p.data.normal_(0.0, 0.3)
    return flow


def test_flow_is_invertible():
    flow = _randomised_flow(6)
    x = torch.randn(2, 6, 5, 7, dtype=torch.float64)
    z, logdet = flow(x)
    assert logdet.shape == (2, 5, 7)
    assert (z - x).abs().max() > 0.1  # it is not the identity
    assert (flow.inverse(z) - x).abs().max() < 1e-4


def test_flow_logdet_matches_autograd():
    flow = _randomised_flow(4)
    x = torch.randn(1, 4, 3, 3, dtype=torch.float64)
    jac = torch.autograd.functional.jacobian(lambda v: flow(v.view_as(x))[0].flatten(), x.flatten())
    sign, logabs = torch.linalg.slogdet(jac)
    assert sign != 0
    assert torch.isclose(flow(x)[1].sum(), logabs, atol=1e-6)


def test_sinkhorn_meets_equipartition():
    gen = torch.Generator().manual_seed(0)
    n, k = 512, 64
    sims = F.normalize(torch.randn(n, 16, generator=gen), dim=1)
    sims = sims @ F.normalize(torch.randn(k, 16, generator=gen), dim=1).t()

    def column_error(assign: torch.Tensor) -> float:
        """Share of the total mass that would have to move to give every prototype n / k."""
        return float((assign.sum(0) - n / k).abs().sum() / (2 * n))

    a3 = sinkhorn(sims, epsilon=0.05, iterations=3)
    assert not a3.requires_grad
    assert torch.allclose(a3.sum(1), torch.ones(n), atol=1e-5)  # each sample: mass 1
    softmax = torch.softmax(sims / 0.05, dim=1)
    assert column_error(a3) < column_error(softmax) / 2
    assert column_error(sinkhorn(sims, 0.05, 10)) < column_error(a3)
    assert column_error(sinkhorn(sims, 0.05, 100)) < 1e-5  # converges to equal prototypes


def test_cell_labels_take_the_majority():
    mask = torch.zeros(1, 4, 4, dtype=torch.uint8)
    mask[0, :2, :2] = 1
    mask[0, 0, 0] = 0
    mask[0, 2:, 2:] = IGNORE
    assert cell_labels(mask, (2, 2)).tolist() == [[[1, 0], [0, IGNORE]]]


def test_row_rank_loss_gains_nothing_from_position_and_rewards_terrain():
    """A score that depends on the row alone sits at log 2 whatever the labels; ranking the
    labeled cells of a row above its unlabeled ones lowers the loss; pairs never cross
    rows, and ignored cells take no part."""
    gen = torch.Generator().manual_seed(0)
    labels = torch.randint(0, 2, (3, 4, 6), generator=gen)
    labels[0, 0, :2] = IGNORE
    by_row = torch.linspace(0.0, 1.0, 4).view(1, 4, 1).expand(3, 4, 6).clone()
    assert row_rank_loss(by_row, labels, 0.1).item() == pytest.approx(math.log(2))
    terrain = (labels == 1).float()
    assert row_rank_loss(terrain, labels, 0.1).item() < 1e-3
    mixed = labels.clone()
    mixed[:, 0] = 1  # a row of positives only: no pair, so its scores have no gradient
    p = by_row.clone().requires_grad_(True)
    row_rank_loss(p, mixed, 0.1).backward()
    assert torch.all(p.grad[:, 0] == 0) and p.grad[:, 1:].abs().sum() > 0


def test_location_rank_loss_gains_nothing_from_row_or_column_and_rewards_terrain():
    """Any score of the cell location alone (row and column) sits at log 2, which the
    within-row ranking does not give a score of the column; ranking positives above the
    unlabeled cells at their own location lowers it; a location whose views are all
    positive has no pair, so its scores get no gradient."""
    gen = torch.Generator().manual_seed(1)
    labels = torch.randint(0, 2, (5, 4, 6), generator=gen)
    labels[0, 0, :2] = IGNORE
    by_place = torch.rand(1, 4, 6, generator=gen).expand(5, 4, 6).clone()
    assert location_rank_loss(by_place, labels, 0.1).item() == pytest.approx(math.log(2))
    assert row_rank_loss(by_place, labels, 0.1).item() != pytest.approx(math.log(2))
    terrain = (labels == 1).float()
    assert location_rank_loss(terrain, labels, 0.1).item() < 1e-3
    mixed = labels.clone()
    mixed[:, 0, 0] = 1
    p = by_place.clone().requires_grad_(True)
    location_rank_loss(p, mixed, 0.1).backward()
    assert torch.all(p.grad[:, 0, 0] == 0) and p.grad.abs().sum() > 0


def test_ranking_is_off_for_corridor_labels_only():
    """A fixed corridor is a place in the picture, not a surface: the ranking that needs
    surface-following labels is switched off for it, and kept for LiDAR labels."""
    from online_trav.config import for_labeler, load_config

    terrain = load_config(None, ["model.row_rank_weight=1"])
    assert for_labeler(terrain, "corridor").model.row_rank_weight == 0
    assert for_labeler(terrain, "lidar") is terrain
    assert terrain.model.row_rank_weight == 1  # the caller's config is left as it was


def test_terrain_preset_ranks_on_cached_features_and_trains_the_heads():
    """The default's ranking works on the fast path: head steps on cached encoder features
    get a ranking term whose gradient reaches the flow and the centre; the paper's preset
    keeps its own objective and labels."""
    from online_trav.config import Config, load_config

    terrain = Config()
    assert terrain.model.row_rank_weight > 0 and terrain.labeling.segments.enabled
    paper = load_config(Path(__file__).parents[1] / "configs" / "paper.yaml")
    assert paper.model.row_rank_weight == 0 and not paper.labeling.segments.enabled
    cfg = tiny_config(row_rank_weight=terrain.model.row_rank_weight)
    model = TravModel(cfg)
    gen = torch.Generator().manual_seed(0)
    features = torch.randn(2, cfg.feature_dim, 4, 6, generator=gen)
    cells = torch.zeros(2, 4, 6, dtype=torch.uint8)
    cells[:, 2:, 2:4] = 1
    losses = total_loss(model.heads(features), cells, features, cfg)
    assert losses["rank"] > 0
    losses["total"].backward()
    assert model.centre.centre.grad.abs().sum() > 0
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in model.flow.parameters())


def test_nt_xent_prefers_matching_views():
    a = F.normalize(torch.randn(4, 8), dim=1)
    matched = nt_xent(a, a.clone(), 0.1)
    shuffled = nt_xent(a, a.roll(1, dims=0), 0.1)
    assert matched < shuffled


def _batch(n: int = 4, size: int = 32) -> tuple[torch.Tensor, torch.Tensor]:
    x = torch.randn(n, 3, size, size)
    mask = torch.zeros(n, size, size, dtype=torch.uint8)
    mask[:, size // 2 :] = 1
    mask[:, :2] = IGNORE
    return x, mask


@pytest.mark.parametrize(
    "changes",
    [
        {},
        {"flow": "mlp"},
        {"unlabeled_loss": False},
        {"view_loss": "reconstruction"},
        {"view_loss": "none", "output_stride": 8},
        {"centres": 3},
        {"width": 0.25},
    ],
)
def test_forward_shapes_and_finite_losses(changes):
    cfg = tiny_config(**changes)
    model = TravModel(cfg)
    x, mask = _batch()
    out = model(x)
    h = 32 // cfg.output_stride
    assert out["p"].shape == (4, h, h) and out["logdet"].shape == (4, h, h)
    assert out["flow"].shape == (4, cfg.feature_dim, h, h)
    assert out["prototype_logits"].shape == (4, cfg.prototypes, h, h)
    losses = total_loss(out, mask, x, cfg)
    assert all(torch.isfinite(v) for v in losses.values())
    assert (losses["ce"] > 0) == cfg.unlabeled_loss
    assert (losses["view"] > 0) == (cfg.view_loss != "none")
    losses["total"].backward()
    grads = [p.grad for p in model.parameters() if p.grad is not None]
    assert grads and all(torch.isfinite(g).all() for g in grads)


def test_several_centres_score_each_pixel_by_the_nearest():
    head = CentreHead(4, count=2)
    with torch.no_grad():
        head.centre.copy_(torch.eye(4)[:2])
    z = torch.zeros(1, 4, 1, 3)
    z[0, 0, 0, 0] = 1.0  # on the first centre
    z[0, 1, 0, 1] = 1.0  # on the second
    z[0, 2, 0, 2] = 1.0  # orthogonal to both
    assert torch.allclose(head(z)[0, 0], torch.tensor([1.0, 1.0, 0.5]))
    # one centre keeps the paper's shape, which older checkpoints hold
    assert CentreHead(4).centre.shape == (4,)


def test_cell_bank_keeps_the_newest_cells_first_in_first_out():
    bank = CellBank(2, size=3)
    assert bank.filled == 0
    bank.push(torch.tensor([[1.0, 0.0], [0.0, 2.0]]))  # stored normalised
    bank.push(torch.tensor([[3.0, 0.0], [0.0, -1.0], [-1.0, 0.0]]))
    assert bank.filled == 3 and int(bank.pushed) == 5
    # the oldest two ((1, 0) and (0, 1)) were overwritten
    stored = {tuple(v.tolist()) for v in bank.vectors}
    assert stored == {(1.0, 0.0), (0.0, -1.0), (-1.0, 0.0)}


def _cells(*vectors) -> torch.Tensor:
    """Vectors as the cells of a 1 x d x 1 x n grid."""
    return torch.tensor(vectors, dtype=torch.float32).t()[None, :, None, :]


def test_bank_readout_scores_by_the_nearest_remembered_positives():
    readout = BankReadout(3, size=8, k=1, contrast=False)
    assert not readout.ready
    z = _cells([1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0])
    readout.remember(z, torch.tensor([[[1, 255, 0]]]))  # only the first is a positive
    assert readout.ready and readout.positives.filled == 1
    probe = _cells([2.0, 0.0, 0.0], [0.0, 0.0, 1.0], [-1.0, 0.0, 0.0])
    assert torch.allclose(readout(probe)[0, 0], torch.tensor([1.0, 0.5, 0.0]))

    contrast = BankReadout(3, size=8, k=1, contrast=True)
    contrast.remember(z, torch.tensor([[[1, 255, 0]]]))
    # as near the positive as the unlabeled cell scores 0.5; nearer the unlabeled one, less
    scores = contrast(_cells([1.0, 0.0, 1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]))[0, 0]
    assert torch.allclose(scores, torch.tensor([0.5, 0.0, 1.0]))


def test_the_model_reads_out_with_the_centre_until_its_bank_holds_cells():
    torch.manual_seed(0)
    model = TravModel(tiny_config(local_weight=0)).eval()  # the published score is the cells'
    centre = TravModel(tiny_config(readout="centre", local_weight=0)).eval()
    centre.load_state_dict(model.state_dict(), strict=False)
    assert centre.bank is None and model.bank is not None
    image = torch.randint(0, 256, (32, 48, 3), dtype=torch.uint8).numpy()
    assert torch.equal(model.score(image), centre.score(image))  # empty bank: the centre
    _, features = model.score_with_features(image)
    z = model.flow(features)[0]
    model.bank.remember(z, torch.ones(z.shape[0], *z.shape[-2:], dtype=torch.long))
    assert not torch.equal(model.score(image), centre.score(image))
    assert 0 <= model.score(image).min() and model.score(image).max() <= 1


def test_score_is_in_unit_range_at_image_size():
    model = TravModel(tiny_config())
    image = torch.randint(0, 256, (45, 70, 3), dtype=torch.uint8).numpy()
    scores = model.score(image)
    assert scores.shape == (1, 45, 70)
    assert scores.min() >= 0 and scores.max() <= 1
    assert model.training  # score leaves the mode as it found it


def test_frames_are_prepared_as_the_replay_memory_stores_them():
    cfg = tiny_config()
    model = TravModel(cfg)
    image = torch.randint(0, 256, (90, 140, 3), dtype=torch.uint8).numpy()
    stored, _ = to_working_size(image, image[..., 0], cfg.image_height, cfg.output_stride)
    assert stored.shape[:2] != image.shape[:2]
    assert torch.equal(model.prepare(image), model.prepare(stored))  # one resize, the same
    assert torch.equal(model.prepare([image, image])[1], model.prepare(stored)[0])
    floats = image.astype("float32") / 255  # float arrays: torch resizes them
    assert model.prepare(floats).shape == model.prepare(image).shape
    with pytest.raises(ValueError):  # one batch, one size
        model.prepare([image, image[:80]])
    with pytest.raises(ValueError, match="traced graph"):  # the baselines stay eager
        TravModel(tiny_config(method="autoencoder")).score_with_features(image, cells=print)


def _no_photometric(**geometry) -> AugmentConfig:
    base = dict(jitter_p=0.0, grayscale_p=0.0, blur_p=0.0, rotation_deg=0.0, perspective_p=0.0)
    return AugmentConfig(**{**base, **geometry})


def test_flip_moves_image_and_mask_together():
    cfg = _no_photometric(crop_size=16, flip_p=1.0)
    image = torch.rand(3, 16, 16)
    mask = torch.zeros(16, 16, dtype=torch.uint8)
    mask[:, :5] = 1
    x, y = augment_views([image], [mask], cfg, torch.Generator().manual_seed(0))
    assert torch.allclose(x[0], image.flip(-1), atol=1e-5)
    assert torch.equal(y[0], mask.flip(-1))


def test_scale_jitter_moves_the_mask_with_the_image_and_the_crop_vertically():
    cfg = _no_photometric(crop_size=16, flip_p=0.0, scale=(1.5, 2.0))
    rows = torch.linspace(0, 1, 16).view(1, 16, 1).expand(3, 16, 32).contiguous()
    mask = (rows[0] > 0.5).to(torch.uint8)  # the lower half is positive
    gen = torch.Generator().manual_seed(0)
    tops = set()
    for _ in range(8):
        x, y = augment_views([rows], [mask], cfg, gen)
        disagree = (y[0] == 1) != (x[0, 0] > 0.5)
        assert disagree.sum() <= 16  # at most the one row at the border
        tops.add(round(float(x[0, 0, 0, 0]), 2))
    assert len(tops) > 2  # crops of the enlarged image start at different heights


def test_geometric_augmentation_keeps_mask_codes():
    cfg = AugmentConfig(crop_size=24, rotation_deg=30.0, perspective_p=1.0)
    gen = torch.Generator().manual_seed(1)
    image = torch.rand(3, 30, 40)
    mask = torch.zeros(30, 40, dtype=torch.uint8)
    mask[15:] = 1
    mask[:, :3] = IGNORE
    x, y = augment_views([image] * 4, [mask] * 4, cfg, gen)
    assert x.shape == (4, 3, 24, 24) and y.shape == (4, 24, 24)
    assert set(y.unique().tolist()) <= {0, 1, IGNORE}
    assert (y == IGNORE).any() and (y == 1).any()  # borders from outside become ignore
    assert 0 <= x.min() and x.max() <= 1
    all_ignore = torch.full((30, 40), IGNORE, dtype=torch.uint8)
    _, y = augment_views([image], [all_ignore], cfg, gen)
    assert (y == IGNORE).all()


@pytest.mark.parametrize("backbone", ["resnet18", "resnet50"])
def test_folding_batchnorm_keeps_the_scores_and_leaves_no_batchnorm(backbone):
    torch.manual_seed(0)
    model = TravModel(tiny_config(backbone=backbone))
    for module in model.modules():  # statistics that are not the identity
        if isinstance(module, torch.nn.BatchNorm2d):
            module.running_mean.uniform_(-0.5, 0.5)
            module.running_var.uniform_(0.5, 2.0)
    model.eval()
    images = torch.rand(2, 3, 48, 64)
    before, features = model.score_with_features(images)
    with pytest.raises(ValueError, match="eval mode"):
        fold_batchnorm(TravModel(tiny_config()))
    folded = fold_batchnorm(model)
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in folded.modules())
    after, folded_features = folded.score_with_features(images)
    torch.testing.assert_close(after, before, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(folded_features, features, atol=1e-4, rtol=1e-4)


def test_realnvp_baseline_density_never_shapes_the_encoder():
    torch.manual_seed(0)
    model = TravModel(tiny_config(method="realnvp"))
    assert all(b.subnet[0].kernel_size == (1, 1) for b in model.flow.blocks)  # per pixel
    assert not hasattr(model, "centre") and not hasattr(model, "prototypes")
    x = torch.randn(4, 3, 32, 32)
    out = model(x)
    masks = torch.ones(4, 32, 32, dtype=torch.uint8)
    losses = realnvp_loss(out, masks, model.cfg, model.nll_centre, model.nll_scale)
    assert set(losses) == {"total", "nll", "view"} and float(model.nll_centre) != 0.0
    density = per_dim_nll(out["flow"], out["logdet"]).mean()
    density.backward()
    encoder = [p for n, p in model.named_parameters() if n.startswith(("backbone", "encoder"))]
    assert all(p.grad is None for p in encoder)  # the flow sees detached features only
    assert any(p.grad is not None for p in model.flow.parameters())
    model.eval()
    score = model.score(torch.rand(1, 3, 48, 64))
    assert score.shape == (1, 48, 64) and 0 <= float(score.min()) <= float(score.max()) <= 1


def test_per_dim_nll_of_the_identity_flow_is_the_standard_normal():
    z = torch.randn(2, 6, 3, 4)
    expected = (0.5 * z.pow(2) + 0.5 * math.log(2 * math.pi)).mean(dim=1)
    torch.testing.assert_close(per_dim_nll(z, torch.zeros(2, 3, 4)), expected)


def test_realnvp_flow_ablation_keeps_the_paper_model_with_per_pixel_couplings():
    model = TravModel(tiny_config(flow="realnvp"))
    assert all(b.subnet[0].kernel_size == (1, 1) for b in model.flow.blocks)
    assert hasattr(model, "centre") and hasattr(model, "prototypes")
    fastflow = TravModel(tiny_config())
    assert [b.subnet[0].kernel_size for b in fastflow.flow.blocks][:2] == [(3, 3), (1, 1)]


def test_border_padding_other_than_zeros_tells_no_cell_where_it_is():
    """A uniform image: with replicate padding every cell of every layer sees the same, so
    the score is one value everywhere; zero padding marks the border, and the score varies.
    Padding changes no parameter name."""
    image = np.full((32, 64, 3), 120, np.uint8)
    torch.manual_seed(0)
    zeros = TravModel(tiny_config(readout="centre", local_weight=0))
    torch.manual_seed(0)
    replicate = TravModel(tiny_config(readout="centre", padding="replicate", local_weight=0))
    assert list(zeros.state_dict()) == list(replicate.state_dict())
    with torch.no_grad():
        flat = replicate.score(image)[0]
        varied = zeros.score(image)[0]
    assert float(flat.max() - flat.min()) < 1e-5
    assert float(varied.max() - varied.min()) > 1e-4


def test_dense_view_loss_pays_for_content_not_for_place_in_the_view():
    """Two views of one image, the second shifted by two cells: features that say which
    part of the image a cell shows find their match; features that say where the cell is in
    its view point at the wrong cell. Cells without a match, or ignored, take no part."""
    from online_trav.model.loss import dense_view_loss

    h, w, stride = 4, 6, 8
    rows, cols = torch.meshgrid(torch.arange(h * stride), torch.arange(w * stride), indexing="ij")
    pixels_a = torch.stack([cols, rows]).float()
    pixels_b = pixels_a + torch.tensor([2.0 * stride, 0.0]).view(2, 1, 1)
    source = torch.stack([pixels_a, pixels_b])
    masks = torch.zeros(2, h * stride, w * stride, dtype=torch.uint8)
    place = torch.eye(h * w).T.reshape(h * w, h, w)  # one-hot of the cell in its view
    by_place = place.expand(2, -1, -1, -1)
    shifted = torch.roll(place, shifts=-2, dims=2)  # one-hot of the image cell it shows
    by_content = torch.stack([place, shifted])
    content = dense_view_loss(by_content, source, masks, 0.1, 0.75 * stride)
    position = dense_view_loss(by_place, source, masks, 0.1, 0.75 * stride)
    assert content.item() < 0.01 < 1.0 < position.item()
    masks[:] = IGNORE
    assert dense_view_loss(by_content, source, masks, 0.1, 0.75 * stride).item() == 0.0


def test_pu_classification_ranks_the_labeled_above_the_unlabeled_at_any_prior():
    """Scores that put labeled cells high and unlabeled low cost less than the reverse, at
    prior 0 (unlabeled as negatives) and under the non-negative PU risk; a batch without
    both kinds gives no gradient."""
    from online_trav.model.loss import pu_classification_loss

    labels = torch.tensor([[[1, 1, 0, 0], [0, 0, IGNORE, 1]]])
    right = torch.where(labels == 1, 0.9, 0.1).float()
    for prior in (0.0, 0.3):
        good = pu_classification_loss(right, labels, prior)
        bad = pu_classification_loss(1 - right, labels, prior)
        assert good.item() < bad.item()
    p = torch.full((1, 2, 4), 0.5, requires_grad=True)
    pu_classification_loss(p, torch.ones(1, 2, 4, dtype=torch.long), 0.0).backward()
    assert p.grad is None or torch.all(p.grad == 0)


@pytest.mark.parametrize("context", [False, True])
def test_the_local_branch_sees_what_a_pixel_looks_like_not_where_it_lies(context):
    """Whatever ``model.padding`` the encoder takes, the local branch replicates its borders:
    a uniform image scores one value everywhere, and content moved across the image moves
    its scores with it (away from the borders), so no pixel learns its place; the scene's
    colour statistics (``local_context``) are the same for every pixel."""
    torch.manual_seed(0)
    model = TravModel(tiny_config(padding="zeros", local_context=context)).eval()
    flat = torch.full((1, 3, 32, 48), 0.3)
    with torch.no_grad():
        scores = model.local(flat)
        assert float(scores.max() - scores.min()) < 1e-5
        image = torch.rand(1, 3, 32, 64)
        moved = torch.roll(image, shifts=9, dims=3)
        reach = 1 + sum(model.cfg.local_dilations)  # pixels from the border it can see
        a, b = model.local(image)[0], model.local(moved)[0]
    assert torch.allclose(a[:, reach : 64 - 9 - reach], b[:, reach + 9 : 64 - reach], atol=1e-5)
    assert model.is_head("local.layers.0.weight")  # the online fast path trains it


def test_the_published_score_blends_the_cells_and_the_local_score():
    """``local_share`` 1 publishes the local score alone, 0 the cells' readout alone, and
    between them their weighted geometric mean; without the branch the cells' readout is
    the score, as in the paper."""
    torch.manual_seed(0)
    model = TravModel(tiny_config()).eval()
    image = torch.randint(0, 256, (32, 48, 3), dtype=torch.uint8).numpy()
    scores = {}
    for share in (0.0, 0.5, 1.0):
        model.cfg = model.cfg.model_copy(update={"local_share": share})
        scores[share] = model.score(image)
    x = model.prepare(image)
    with torch.no_grad():
        local = F.interpolate(torch.sigmoid(model.local(x))[:, None], size=(32, 48),
                              mode="bilinear", align_corners=False)[:, 0]
    assert torch.allclose(scores[1.0], local, atol=1e-6)
    assert torch.allclose(scores[0.5], (scores[0.0] * scores[1.0]).sqrt(), atol=1e-5)
    bare = TravModel(tiny_config(local_weight=0))
    assert bare.local is None and not any(n.startswith("local.") for n in bare.state_dict())


def test_local_loss_teaches_the_colour_of_the_labeled_pixels_wherever_they_lie():
    """Labeled pixels of one colour in the lower middle of every image, the same colour
    unlabeled elsewhere too, and another colour around them: trained on the pixel masks as
    a PU classifier, the branch scores that colour above the other at every place, at the
    top of the image where no pixel was ever labeled as at the bottom."""
    from online_trav.model.local import LocalAppearance
    from online_trav.model.loss import local_pu_loss

    torch.manual_seed(0)
    branch = LocalAppearance(8, [1, 2])
    optimiser = torch.optim.Adam(branch.parameters(), lr=1e-2)
    rows, cols = torch.meshgrid(torch.arange(24), torch.arange(32), indexing="ij")
    for _ in range(60):
        ground = torch.rand(4, 1, 24, 32) < 0.5  # where the ground colour lies
        image = torch.where(ground, torch.tensor([0.2, 0.6, 0.1]).view(1, 3, 1, 1),
                            torch.tensor([0.6, 0.5, 0.2]).view(1, 3, 1, 1))
        image = image + 0.05 * torch.randn_like(image)
        labeled = ground[:, 0] & (rows >= 16) & (cols >= 8) & (cols < 24)
        masks = labeled.to(torch.uint8)
        loss = local_pu_loss(branch(image), masks, 0.0)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    branch.eval()
    with torch.no_grad():
        top = branch(torch.tensor([0.2, 0.6, 0.1]).view(1, 3, 1, 1).expand(1, 3, 24, 32))
        other = branch(torch.tensor([0.6, 0.5, 0.2]).view(1, 3, 1, 1).expand(1, 3, 24, 32))
    assert float(top[0, :8].min()) > float(other[0, :8].max())


def test_the_local_branch_runs_channels_last_and_scores_as_the_contiguous_layout_does():
    """The branch keeps its weights channels-last (a training step about a fifth cheaper on
    CPU), takes inputs of either layout, and scores and trains as the contiguous layout
    would; weights from a contiguous copy load into it."""
    torch.manual_seed(0)
    branch = LocalAppearance(8, [1, 2])
    assert branch.layers[0].weight.is_contiguous(memory_format=torch.channels_last)
    plain = LocalAppearance(8, [1, 2]).to(memory_format=torch.contiguous_format)
    plain.load_state_dict(branch.state_dict())
    branch.load_state_dict(plain.state_dict())
    assert branch.layers[0].weight.is_contiguous(memory_format=torch.channels_last)
    x = torch.randn(2, 3, 20, 24)
    branch.eval(), plain.eval()
    with torch.no_grad():
        assert torch.allclose(branch(x), plain.layers(x)[:, 0], atol=1e-5)
    branch.train(), plain.train()
    branch(x).mean().backward()
    plain.layers(x)[:, 0].mean().backward()
    for mine, theirs in zip(branch.parameters(), plain.parameters(), strict=True):
        assert torch.allclose(mine.grad, theirs.grad, atol=1e-5)


@pytest.mark.parametrize("context", [False, True])
def test_the_onnx_runtime_branch_scores_as_the_torch_branch_does(context):
    """The predictor's branch on ONNX Runtime (written from the layers: edge padding, the
    dilated convolutions, ReLU) gives torch's logits within 1e-3, BatchNorm statistics
    trained or folded, and a copy that later training does not reach."""
    from online_trav.model.onnx_branch import OnnxBranch

    torch.manual_seed(1)
    branch = LocalAppearance(8, [1, 2, 4], context=context)
    for layer in branch.layers:
        if isinstance(layer, torch.nn.BatchNorm2d):  # statistics away from the identity
            layer.running_mean.uniform_(-0.5, 0.5)
            layer.running_var.uniform_(0.5, 2.0)
            layer.weight.data.uniform_(0.5, 1.5)
    branch.eval()
    x = torch.randn(2, 3, 21, 34)
    onnx = OnnxBranch(branch)
    folded = OnnxBranch(fold_batchnorm(copy.deepcopy(branch)))
    with torch.no_grad():
        expected = branch(x)
        assert expected.shape == onnx(x).shape == (2, 21, 34)
        assert float((onnx(x) - expected).abs().max()) < 1e-3
        assert float((folded(x) - expected).abs().max()) < 1e-3
        for p in branch.parameters():
            p.add_(0.5)
        assert float((onnx(x) - expected).abs().max()) < 1e-3
        assert float((onnx(x) - branch(x)).abs().max()) > 1e-2  # the change shows in torch


def test_the_onnx_branch_graph_is_in_a_file_format_older_runtimes_load():
    """onnx stamps its own newest IR version by default (14 for onnx 1.24), which ONNX
    Runtime 1.19 refuses ("max supported IR version: 10"); the graph asks for 8, the oldest
    that opset 17 allows."""
    import onnx

    from online_trav.model.onnx_branch import IR_VERSION, OPSET, branch_graph

    graph = onnx.load_from_string(branch_graph(LocalAppearance(4, [1]).eval()))
    assert graph.ir_version == IR_VERSION == 8
    assert [o.version for o in graph.opset_import] == [OPSET]
    onnx.checker.check_model(graph)
