"""The network, its augmentations and offline training."""

from __future__ import annotations

from typing import Literal

from pydantic import Field

from online_trav.config.base import PositiveRange, Section

IMAGENET_MEAN = [0.485, 0.456, 0.406]
IMAGENET_STD = [0.229, 0.224, 0.225]


class ModelConfig(Section):
    """PSPNet encoder, FastFlow, heads and losses (docs/design.md; paper values where given)."""

    backbone: Literal["resnet18", "resnet34", "resnet50"] = Field(
        "resnet18", description="ResNet trunk (paper: resnet50; resnet18 is the CPU preset)"
    )
    weights: str | None = Field(
        None,
        description="local torchvision ResNet state_dict to start from (never downloaded;"
        " needs width 1, configs/full_width.yaml)",
    )
    output_stride: Literal[8, 16, 32] = Field(
        16, description="backbone stride, reached by dilating layer3/layer4 (PSPNet: 8)"
    )
    width: float = Field(
        0.5,
        gt=0,
        le=4,
        description="channel multiplier of the trunk's stages (torchvision's files need 1;"
        " configs/full_width.yaml)",
    )
    image_height: int = Field(
        112,
        gt=0,
        description="images are resized to this height (aspect kept) to learn and score",
    )
    padding: Literal["zeros", "replicate", "reflect"] = Field(
        "zeros",
        description="how convolutions pad the border: zeros (torchvision's) tell every cell"
        " where the image border is, so the network can learn where drivable ground"
        " usually lies; replicate and reflect do not",
    )
    pixel_mean: list[float] = Field(IMAGENET_MEAN, description="input normalisation (ImageNet)")
    pixel_std: list[float] = Field(IMAGENET_STD, description="input normalisation (ImageNet)")
    feature_dim: int = Field(128, gt=1, description="per-pixel feature size d (paper: 128)")
    pyramid_bins: list[int] = Field(
        [1, 2, 3, 6],
        description="PSPNet pooling bins, cells per side of each pooled grid (paper)",
    )
    pyramid_channels: int = Field(128, gt=0, description="channels of each pyramid branch")
    flow: Literal["fastflow", "realnvp", "mlp"] = Field(
        "fastflow",
        description="'realnvp' (per-pixel couplings) and 'mlp' are the paper's ablations"
        " 'Real-NVP instead of FastFlow' and 'MLP instead of flow'",
    )
    flow_blocks: int = Field(8, gt=0, description="coupling blocks (paper: 8)")
    flow_hidden_ratio: float = Field(1.0, gt=0, description="subnet width / d (FastFlow: 1.0)")
    flow_clamp: float = Field(2.0, gt=0, description="soft clamp of log-scales (FastFlow: 2.0)")
    flow_seed: int = Field(0, description="seed of the fixed channel permutations")
    centres: int = Field(
        1,
        ge=1,
        description="traversable centres C_p; p takes the nearest (paper: 1)",
    )
    prototypes: int = Field(256, gt=1, description="K prototypes for unlabeled pixels (paper)")
    readout: Literal["centre", "positives", "contrast"] = Field(
        "positives",
        description="how a cell's flow vector z becomes its score: 'centre' (the paper's p,"
        " the cosine to C_p), 'positives' (mean cosine to its bank_k most similar remembered"
        " positive cells), 'contrast' (that minus the same to unlabeled cells)",
    )
    bank_size: int = Field(
        4096, gt=0, description="cells each readout bank remembers (first in, first out)"
    )
    bank_k: int = Field(5, gt=0, description="nearest remembered cells a bank readout averages")
    cluster_on: Literal["flow", "encoder"] = Field(
        "flow",
        description="features the prototypes cluster: flow z (spreads unlabeled pixels"
        " away from C_p) or encoder f",
    )
    prototype_temperature: float = Field(0.1, gt=0, description="softmax temperature (SwAV)")
    sinkhorn_iterations: int = Field(3, gt=0, description="Sinkhorn-Knopp iterations (paper)")
    sinkhorn_epsilon: float = Field(0.05, gt=0, description="Sinkhorn entropy weight (SwAV)")
    logdet_weight: float = Field(
        0.01, ge=0, description="weight of the per-dimension log|det J| term in L_OCC"
    )
    unlabeled_loss: bool = Field(True, description="False: ablation 'without unlabeled pixels'")
    row_rank_weight: float = Field(
        1.0,
        ge=0.0,
        description="weight of the within-row PU ranking loss: each positive cell's p ranked"
        " above the unlabeled cells of the same row (0: the paper's objective,"
        " configs/paper.yaml; off for corridor labels, see for_labeler)",
    )
    location_rank_weight: float = Field(
        0.0,
        ge=0.0,
        description="weight of the position-free PU ranking loss: each positive cell's p"
        " ranked above the unlabeled cells at the same cell location in the other views of"
        " the batch (0: the paper's objective)",
    )
    pu_weight: float = Field(
        0.0,
        ge=0.0,
        description="weight of the PU classification of p: labeled positives against"
        " unlabeled cells, binary cross-entropy (0: the paper's objective)",
    )
    pu_prior: float = Field(
        0.0,
        ge=0.0,
        lt=1.0,
        description="share of traversable cells among the unlabeled for the non-negative PU"
        " risk (0: unlabeled cells count as negatives)",
    )
    local_weight: float = Field(
        1.0,
        ge=0.0,
        description="weight of the local appearance branch's PU loss (0: no branch, the"
        " paper's model): a few convolutions on the image that see a pixel's neighbourhood"
        " and not its place in the picture, trained on labeled against unlabeled pixels"
        " (docs/design.md, the local appearance score)",
    )
    local_channels: int = Field(
        16,
        gt=0,
        description="channels of the local branch (32 scored higher offline, but a step"
        " costs 3.7 times as much, and online the steps decide)",
    )
    local_dilations: list[int] = Field(
        [1, 2, 4],
        min_length=1,
        description="dilation of each 3x3 convolution of the local branch: its reach is"
        " 1 + 2 * sum of them pixels of the working image",
    )
    local_context: bool = Field(
        False,
        description="give the local branch the image's mean and spread of each colour as six"
        " more inputs at every pixel: how the scene is lit and covered, nothing of where a"
        " pixel lies",
    )
    local_share: float = Field(
        1.0,
        ge=0.0,
        le=1.0,
        description="share of the local score in the published one, a weighted geometric"
        " mean with the cells' readout (1: the local score alone)",
    )
    dense_weight: float = Field(
        0.0,
        ge=0.0,
        description="weight of the dense view loss: each encoder cell must find the cell of"
        " the other view that shows the same place of the image among all cells of the batch"
        " (0: the paper's objective)",
    )
    dense_temperature: float = Field(0.2, gt=0.0, description="temperature of the dense view loss")
    dense_radius_cells: float = Field(
        0.75,
        gt=0.0,
        description="cells of two views match where their source pixels lie at most this many"
        " cells apart",
    )
    row_rank_temperature: float = Field(
        0.1, gt=0.0, description="scale of the score differences in the ranking losses"
    )
    view_loss: Literal["contrastive", "reconstruction", "none"] = Field(
        "contrastive", description="third loss; 'reconstruction' and 'none' are ablations"
    )
    contrastive_hidden: int = Field(128, gt=0, description="hidden width of the view MLP")
    contrastive_dim: int = Field(128, gt=0, description="embedding size of the view head")
    contrastive_temperature: float = Field(0.1, gt=0, description="NT-Xent temperature (paper)")
    method: Literal["ours", "realnvp", "autoencoder"] = Field(
        "ours",
        description="ours: the paper's model; baselines, offline only: realnvp (after"
        " Wellhausen et al. 2020), autoencoder (after Schmid et al. 2022)",
    )


class AugmentConfig(Section):
    """Per-view augmentations; geometric ones move the PU mask too (docs/design.md).

    Colour is kept milder than SimCLR's: L_OCC is taken on the augmented views, so strong
    hue, saturation and grayscale changes teach the model that dirt may be grey or beige,
    which is what rock fields and tall grass look like (docs/settings.md, augment)."""

    crop_size: int = Field(
        112,
        gt=0,
        description="side of the square random crop (px; paper: 256)",
    )
    scale: PositiveRange = Field(
        (1.0, 1.0),
        description="each image is first resized by a factor drawn from this range, so"
        " that crops of an enlarged image also move vertically and objects change size",
    )
    flip_p: float = Field(0.5, ge=0, le=1, description="horizontal flip probability")
    brightness: float = Field(0.4, ge=0, description="colour jitter strength (SimCLR: 0.8*0.5)")
    contrast: float = Field(0.4, ge=0, description="colour jitter strength (SimCLR)")
    saturation: float = Field(0.2, ge=0, description="colour jitter strength (SimCLR: 0.4)")
    hue: float = Field(
        0.02, ge=0, le=0.5, description="hue shift as a fraction of a turn (SimCLR: 0.1)"
    )
    jitter_p: float = Field(0.8, ge=0, le=1, description="colour jitter probability (SimCLR)")
    grayscale_p: float = Field(0.0, ge=0, le=1, description="grayscale probability (SimCLR: 0.2)")
    blur_p: float = Field(0.5, ge=0, le=1, description="Gaussian blur probability (SimCLR)")
    blur_sigma: list[float] = Field([0.1, 2.0], description="blur sigma range in px (SimCLR)")
    rotation_deg: float = Field(10.0, ge=0, description="largest rotation either way")
    perspective_p: float = Field(0.5, ge=0, le=1, description="random perspective probability")
    perspective_scale: float = Field(
        0.2, ge=0, lt=1, description="corner displacement / size (torchvision default 0.5)"
    )


class TrainConfig(Section):
    """Offline training (paper: 60 epochs, batch 64, Adam lr 1e-3, polynomial decay)."""

    epochs: int = Field(
        30,
        gt=0,
        description="passes over the label set (paper: 60)",
    )
    batch_size: int = Field(8, gt=0, description="images per step, two views each (paper: 64)")
    lr: float = Field(1e-3, gt=0, description="Adam learning rate (paper: 1e-3)")
    weight_decay: float = Field(0.0, ge=0, description="Adam weight decay")
    poly_power: float = Field(0.9, ge=0, description="lr * (1 - step/total)^power (PSPNet: 0.9)")
    max_minutes: float | None = Field(
        30.0, gt=0, description="wall-clock budget; ends cleanly with a checkpoint"
    )
    workers: int = Field(0, ge=0, description="DataLoader worker processes")
    threads: int | None = Field(None, gt=0, description="torch CPU threads (None: torch's)")
    seed: int = Field(0, description="seed of initialisation, sampling and augmentation")
