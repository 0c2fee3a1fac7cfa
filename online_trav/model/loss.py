"""The paper's objective: L_OCC on positives, L_CE on unlabeled pixels, a view loss; and
the PU ranking losses that make position unprofitable (within a row; at one cell location).

Labels live at image resolution; losses are taken on feature cells, each labelled by the
majority code of its pixels (1 positive, 0 unlabeled, 255 ignore), so no threshold is
needed.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F

from online_trav.config import ModelConfig
from online_trav.frames import IGNORE

CODES = (0, 1, IGNORE)


def cell_labels(mask: torch.Tensor, size: tuple[int, int]) -> torch.Tensor:
    """B x H x W PU masks -> B x h x w, each cell the most frequent code among its pixels."""
    votes = torch.stack([(mask == c).float() for c in CODES], dim=1)
    votes = F.adaptive_avg_pool2d(votes, size)
    return mask.new_tensor(CODES)[votes.argmax(dim=1)]


@torch.no_grad()
def sinkhorn(scores: torch.Tensor, epsilon: float, iterations: int) -> torch.Tensor:
    """SwAV's Sinkhorn-Knopp: soft assignments A (N x K) of N samples to K prototypes whose
    rows sum to 1 and whose columns each sum to N / K (equipartition). No gradient."""
    q = torch.exp((scores - scores.max()) / epsilon).t()  # K x N
    q /= q.sum()
    k, n = q.shape
    for _ in range(iterations):
        q /= q.sum(dim=1, keepdim=True)
        q /= k
        q /= q.sum(dim=0, keepdim=True)
        q /= n
    return (q * n).t()


def occ_loss(
    p: torch.Tensor,
    logdet: torch.Tensor,
    positive: torch.Tensor,
    dim: int,
    weight: float,
    cap: float | None = None,
) -> torch.Tensor:
    """mean(1 - p) over positive cells minus ``weight`` * mean(log|det J|) / d: the log-det
    term keeps the flow from shrinking everything onto C_p (a constant flow). ``cap``
    bounds the per-dimension log-det that is rewarded, so the flow cannot keep gaining by
    expanding volume (it does, without end, when nothing else shapes it)."""
    if not positive.any():
        return p.sum() * 0.0
    volume = logdet[positive] / dim
    if cap is not None:
        volume = volume.clamp(max=cap)
    return (1.0 - p[positive]).mean() - weight * volume.mean()


def prototype_loss(logits: torch.Tensor, unlabeled: torch.Tensor, cfg: ModelConfig) -> torch.Tensor:
    """L_CE = -mean(sum_k A log Q) over unlabeled cells, A from Sinkhorn on the detached
    similarities, Q their temperature softmax."""
    if not unlabeled.any():
        return logits.sum() * 0.0
    sims = logits.permute(0, 2, 3, 1)[unlabeled]  # N x K
    targets = sinkhorn(sims.detach(), cfg.sinkhorn_epsilon, cfg.sinkhorn_iterations)
    log_q = F.log_softmax(sims / cfg.prototype_temperature, dim=1)
    return -(targets * log_q).sum(dim=1).mean()


def row_rank_loss(p: torch.Tensor, labels: torch.Tensor, temperature: float) -> torch.Tensor:
    """Within-row PU ranking: mean softplus((p_u - p_l) / temperature) over (labeled
    positive, unlabeled) cell pairs of the same row of the batch. Position cannot pay here:
    a score that depends on the row alone leaves it at log 2. It stays valid with unlabeled
    positives, since the AUC of positives against unlabeled cells is a linear function of
    that against the negatives among them (labels selected at random within a row)."""
    total, pairs = p.sum() * 0.0, 0
    for r in range(p.shape[-2]):
        row, codes = p[:, r].reshape(-1), labels[:, r].reshape(-1)
        pos, unl = row[codes == 1], row[codes == 0]
        if len(pos) and len(unl):
            total = total + F.softplus((unl[None, :] - pos[:, None]) / temperature).sum()
            pairs += len(pos) * len(unl)
    return total / max(pairs, 1)


def pu_classification_loss(p: torch.Tensor, labels: torch.Tensor, prior: float) -> torch.Tensor:
    """Labeled positives against unlabeled cells as a classifier of p: with ``prior`` 0 the
    unlabeled cells are taken for negatives (labeled against unlabeled), else the
    non-negative PU risk of Kiryo et al. (2017) with that share of traversable cells among
    the unlabeled. Where labels are chosen by place (the wheels' path), the odds of a cell
    being labeled are its odds of being traversable times a factor of its place, so at any
    one place the two rank the same: the ranking the position-free AUROC asks for."""
    eps = 1e-6
    q = p.clamp(eps, 1 - eps)
    return _pu_risk(-torch.log(q), -torch.log(1 - q), labels, prior)


def local_pu_loss(logits: torch.Tensor, masks: torch.Tensor, prior: float) -> torch.Tensor:
    """The local appearance branch's objective: its per-pixel logits (B x H x W) as a PU
    classifier of the views' pixel masks (1 labeled, 0 unlabeled, 255 ignore), as
    ``pu_classification_loss`` takes p."""
    return _pu_risk(F.softplus(-logits), F.softplus(logits), masks, prior)


def _pu_risk(
    as_positive: torch.Tensor, as_negative: torch.Tensor, labels: torch.Tensor, prior: float
) -> torch.Tensor:
    """Cross-entropy of labeled (1) against unlabeled (0) elements given each one's loss as
    a positive and as a negative: unlabeled taken for negatives with ``prior`` 0, else
    Kiryo et al.'s non-negative PU risk."""
    pos, unl = labels == 1, labels == 0
    if not pos.any() or not unl.any():
        return as_positive.sum() * 0.0
    if prior == 0:
        return (as_positive[pos].sum() + as_negative[unl].sum()) / (pos.sum() + unl.sum())
    negative_risk = as_negative[unl].mean() - prior * as_negative[pos].mean()
    return prior * as_positive[pos].mean() + negative_risk.clamp(min=0)


def location_rank_loss(p: torch.Tensor, labels: torch.Tensor, temperature: float) -> torch.Tensor:
    """Position-free PU ranking: mean softplus((p_u - p_l) / temperature) over (labeled
    positive, unlabeled) cell pairs at *the same cell location* in two views of the batch.
    The within-row ranking cancels the row but not the column, which a CNN sees too (its
    padding); here any score that depends on the location alone stays at log 2, so only
    what a cell looks like can lower it."""
    pos, unl = (labels == 1).float(), (labels == 0).float()
    pairs = pos[:, None] * unl[None, :]  # B x B x h x w: view i positive, view j unlabeled
    count = pairs.sum()
    if count == 0:
        return p.sum() * 0.0
    diff = (p[None, :] - p[:, None]) / temperature  # p_j - p_i
    return (F.softplus(diff) * pairs).sum() / count


def dense_view_loss(
    features: torch.Tensor,
    source_pixels: torch.Tensor,
    masks: torch.Tensor,
    temperature: float,
    radius: float,
) -> torch.Tensor:
    """Dense contrast between the two views of each image (view i and i + N): a cell's
    feature must pick out the cell of the other view that shows the same place of the image
    (its source pixels within ``radius``) among all cells of the other views of the batch.
    The views crop, flip, rotate and warp the image differently, so the same content sits at
    another place in each: a feature that encodes where a cell is in the picture, not what
    it shows, cannot pay here."""
    n = features.shape[0] // 2
    size = tuple(features.shape[-2:])
    valid = F.adaptive_avg_pool2d((masks != IGNORE).float()[:, None], size)[:, 0] > 1 - 1e-6
    where = F.adaptive_avg_pool2d(source_pixels.to(features), size).flatten(2).transpose(1, 2)
    z = F.normalize(features, dim=1).flatten(2).transpose(1, 2)  # B x cells x d
    valid = valid.flatten(1)
    ab = _matched_nce(z[:n], z[n:], where[:n], where[n:], valid[:n], valid[n:], temperature, radius)
    ba = _matched_nce(z[n:], z[:n], where[n:], where[:n], valid[n:], valid[:n], temperature, radius)
    return (ab + ba) / 2


def _matched_nce(za, zb, wa, wb, va, vb, temperature: float, radius: float) -> torch.Tensor:
    """InfoNCE of each valid cell of views a against every valid cell of views b, the
    positive its nearest cell in source pixels of the same image (within ``radius``)."""
    n, cells, d = za.shape
    dist = torch.cdist(wa, wb).masked_fill(~vb[:, None, :], float("inf"))
    nearest, match = dist.min(dim=2)  # n x cells
    keep = (va & (nearest < radius)).flatten()
    if not keep.any():
        return za.sum() * 0.0
    logits = za.reshape(-1, d)[keep] @ zb.reshape(-1, d).t() / temperature
    logits = logits.masked_fill(~vb.flatten()[None, :], float("-inf"))
    target = (match + cells * torch.arange(n, device=match.device)[:, None]).flatten()[keep]
    return F.cross_entropy(logits, target)


def nt_xent(a: torch.Tensor, b: torch.Tensor, temperature: float) -> torch.Tensor:
    """SimCLR's NT-Xent over the 2N L2-normalised views; a[i] and b[i] are positives."""
    z = torch.cat([a, b], dim=0)
    sim = z @ z.t() / temperature
    sim.fill_diagonal_(float("-inf"))
    n = a.shape[0]
    target = torch.cat([torch.arange(n, 2 * n), torch.arange(0, n)]).to(z.device)
    return F.cross_entropy(sim, target)


def total_loss(
    out: dict[str, torch.Tensor],
    masks: torch.Tensor,
    inputs: torch.Tensor,
    cfg: ModelConfig,
    logdet_cap: float | None = None,
) -> dict[str, torch.Tensor]:
    """Sum of the three means for a batch of 2N views (view i and i + N are one image).

    Returns ``total`` and the terms ``occ``, ``ce``, ``rank``, ``view``, ``local`` (detached
    copies for logging).
    """
    labels = cell_labels(masks, tuple(out["p"].shape[-2:]))
    occ = occ_loss(
        out["p"], out["logdet"], labels == 1, cfg.feature_dim, cfg.logdet_weight, logdet_cap
    )
    zero = out["p"].new_zeros(())  # a switched-off term (not occ * 0, which logs as -0.000)
    ce = zero
    if cfg.unlabeled_loss:
        ce = prototype_loss(out["prototype_logits"], labels == 0, cfg)
    rank = zero
    if cfg.row_rank_weight > 0:
        rank = cfg.row_rank_weight * row_rank_loss(out["p"], labels, cfg.row_rank_temperature)
    if cfg.pu_weight > 0:
        rank = rank + cfg.pu_weight * pu_classification_loss(out["p"], labels, cfg.pu_prior)
    if cfg.location_rank_weight > 0:
        rank = rank + cfg.location_rank_weight * location_rank_loss(
            out["p"], labels, cfg.row_rank_temperature
        )
    if cfg.dense_weight > 0 and "source_pixels" in out:
        view = cfg.dense_weight * dense_view_loss(
            out["features"], out["source_pixels"], masks, cfg.dense_temperature,
            cfg.dense_radius_cells * cfg.output_stride,
        )
    else:
        view = zero
    local = zero
    if "local" in out:
        local = cfg.local_weight * local_pu_loss(out["local"], masks, cfg.pu_prior)
    if "embedding" in out:
        a, b = out["embedding"].chunk(2, dim=0)
        view = view + nt_xent(a, b, cfg.contrastive_temperature)
    elif "reconstruction" in out:
        view = view + F.mse_loss(out["reconstruction"], inputs)
    total = occ + ce + rank + view + local
    return {
        "total": total,
        "occ": occ.detach(),
        "ce": ce.detach(),
        "rank": rank.detach(),
        "view": view.detach(),
        "local": local.detach(),
    }


def supervised_loss(p: torch.Tensor, masks: torch.Tensor) -> dict[str, torch.Tensor]:
    """The supervised upper bound's objective: binary cross-entropy of the score p against
    ground-truth masks (1 traversable, 0 not, 255 ignore), taken on feature cells as
    ``total_loss`` takes the PU labels."""
    labels = cell_labels(masks, tuple(p.shape[-2:]))
    known = labels != IGNORE
    if not known.any():
        bce = p.sum() * 0.0
    else:
        eps = 1e-6
        bce = F.binary_cross_entropy(p[known].clamp(eps, 1 - eps), labels[known].float())
    return {"total": bce, "bce": bce.detach()}


def autoencoder_loss(
    reconstruction: torch.Tensor, inputs: torch.Tensor, masks: torch.Tensor, scale: torch.Tensor
) -> dict[str, torch.Tensor]:
    """The autoencoder baseline's objective: mean squared reconstruction error of the
    positive pixels only (it learns to reconstruct the ground driven on, so the error
    rises elsewhere). Updates ``scale``, the running mean of that error that the score is
    measured in."""
    error = (reconstruction - inputs).pow(2).mean(dim=1)
    positive = masks == 1
    if not positive.any():
        recon = error.sum() * 0.0
    else:
        recon = error[positive].mean()
        with torch.no_grad():
            scale.lerp_(recon.detach().clamp(min=1e-6), 0.05)
    return {"total": recon, "recon": recon.detach()}


LOG_2PI = math.log(2 * math.pi)


def per_dim_nll(z: torch.Tensor, logdet: torch.Tensor) -> torch.Tensor:
    """Negative log-likelihood per dimension (B x h x w) of features under a flow to a
    standard normal: 0.5 |z|^2 / d + 0.5 log 2 pi - log|det J| / d."""
    d = z.shape[1]
    return 0.5 * z.pow(2).mean(dim=1) + 0.5 * LOG_2PI - logdet / d


def realnvp_loss(
    out: dict[str, torch.Tensor],
    masks: torch.Tensor,
    cfg: ModelConfig,
    centre: torch.Tensor,
    scale: torch.Tensor,
) -> dict[str, torch.Tensor]:
    """The Real-NVP baseline's objective: the flow's likelihood of positive cells (on
    detached features) plus the contrastive loss that alone trains the encoder. Updates
    ``centre`` and ``scale``, running mean and spread of the positives' NLL."""
    labels = cell_labels(masks, tuple(out["flow"].shape[-2:]))
    nll = per_dim_nll(out["flow"], out["logdet"])
    positive = labels == 1
    density = nll[positive].mean() if positive.any() else nll.sum() * 0.0
    if positive.sum() > 1:
        with torch.no_grad():
            centre.lerp_(nll[positive].mean(), 0.05)
            scale.lerp_(nll[positive].std().clamp(min=1e-3), 0.05)
    a, b = out["embedding"].chunk(2, dim=0)
    view = nt_xent(a, b, cfg.contrastive_temperature)
    return {"total": density + view, "nll": density.detach(), "view": view.detach()}
