"""The publishing guard: the newest frames are held out of training, and an update that
scores them worse than the published weights never reaches the predictor."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parent))
from test_online import SOURCE, tiny  # noqa: E402

from online_trav.model import TravModel  # noqa: E402
from online_trav.model.preprocess import working_size  # noqa: E402
from online_trav.online.features import CELLS, FEATURES  # noqa: E402
from online_trav.online.session import Session  # noqa: E402
from online_trav.online.trainer import OnlineTrainer  # noqa: E402
from online_trav.sources import open_source  # noqa: E402
from replay import Derived, ReplayItem, ReplayMemory  # noqa: E402

GUARDED = ("model.readout=centre", "online.average_decay=0", "online.guard_frames=4",
           "online.min_frames=1", "model.local_weight=0")  # the cells' readout publishes


def _separable_memory(
    path: Path, config, frames: int = 8, coloured: bool = False
) -> tuple[ReplayMemory, np.ndarray]:
    """Frames whose cached features point along +v in the labeled cells, -v elsewhere; the
    direction v. An identity flow and a centre at v rank every labeled cell first.
    ``coloured``: the images green in the labeled cells and yellow elsewhere, with their
    pixel masks, for the local appearance branch."""
    model = config.model
    h, w = working_size(48, 128, model.image_height, model.output_stride)
    grid = (h // model.output_stride, w // model.output_stride)
    rng = np.random.default_rng(0)
    v = rng.normal(size=model.feature_dim).astype(np.float32)
    v /= np.linalg.norm(v)
    memory = ReplayMemory(path, capacity_frames=100)
    for index in range(frames):
        cells = (rng.random(grid) < 0.3).astype(np.uint8)
        sign = np.where(cells == 1, 1.0, -1.0)[None]
        noise = rng.normal(scale=0.05, size=(model.feature_dim, *grid))
        features = (sign * v[:, None, None] + noise).astype(np.float16)
        image = rng.integers(0, 255, size=(h, w, 3), dtype=np.uint8)
        mask = np.zeros((h, w), np.uint8)
        if coloured:
            stride = model.output_stride
            mask = np.kron(cells, np.ones((stride, stride), np.uint8))
            colour = np.where(mask[..., None] == 1, (60, 150, 40), (150, 130, 60))
            image = np.clip(colour + rng.normal(scale=8, size=(h, w, 3)), 0, 255).astype(np.uint8)
        memory.insert(
            ReplayItem(
                image=image,
                mask=mask,
                frame_index=index,
                derived=Derived({FEATURES: features, CELLS: cells}, 0),
            )
        )
    return memory, v


def _set_centre(trainer: OnlineTrainer, direction: np.ndarray) -> np.ndarray:
    """The centre at where the flow takes features along ``direction``; returns it."""
    with torch.no_grad():
        z = trainer.model.flow(torch.from_numpy(direction)[None, :, None, None])[0]
        trainer.model.centre.centre.copy_(z[0, :, 0, 0])
    return z[0, :, 0, 0].numpy()


def test_the_newest_frames_are_held_out_of_every_draw(tmp_path):
    memory, _ = _separable_memory(tmp_path / "r.db", tiny(*GUARDED))
    trainer = OnlineTrainer(tiny(*GUARDED), memory, tmp_path)
    held = set(memory.newest(4))
    drawn = {r.frame_id for _ in range(50) for r in memory.sample_derived(8, 0)}
    drawn |= {it.id for _ in range(20) for it in memory.sample(4)}
    assert len(held) == 4 and drawn and not drawn & held
    assert trainer.ready  # 8 frames, 4 held out, min_frames 1


def test_a_harmful_update_is_rejected_and_undone_a_good_one_published(tmp_path):
    config = tiny(*GUARDED)
    memory, v = _separable_memory(tmp_path / "r.db", config)
    trainer = OnlineTrainer(config, memory, tmp_path)
    centre = _set_centre(trainer, v)  # a good update: every labeled cell ranked first
    assert trainer._offer("head")
    good_version = trainer.board.version
    _, published = trainer.board.newest(-1)
    np.testing.assert_allclose(published.centre.centre.numpy(), centre, atol=1e-6)

    _set_centre(trainer, -v)  # a deliberately harmful one: the ranking turned over
    assert not trainer._offer("head")
    assert trainer.board.version == good_version  # never published
    np.testing.assert_allclose(trainer.model.centre.centre.detach().numpy(), centre, atol=1e-6)

    with torch.no_grad():  # a harmful encoder: every cell's features alike
        for p in trainer.model.encoder_parameters():
            p.zero_()
    assert not trainer._offer("encoder")  # judged on the slice's images, encoded anew
    assert trainer.board.version == good_version
    assert any(p.abs().sum() > 0 for p in trainer.model.encoder_parameters())  # undone
    verdicts = trainer.publish_guard.summary()
    assert verdicts["head"] == {"judged": 2, "rejected": 1}
    assert verdicts["encoder"] == {"judged": 1, "rejected": 1}
    memory.close()


def test_the_guard_judges_the_local_branch_that_the_published_score_comes_from(tmp_path):
    """With the local appearance branch the published score is its own, so the guard
    judges it at head steps too: a branch that learned the labeled colour is published;
    the same branch turned over (every logit negated) is rejected and undone."""
    from online_trav.learning.step import local_loss
    from online_trav.online.trainer import _images_and_masks

    config = tiny(*GUARDED[:-1])
    memory, _ = _separable_memory(tmp_path / "r.db", config, coloured=True)
    # from scratch the branch's score alone is not guarded (``OnlineTrainer.guarded``); a
    # warm start is, from untrained weights here so that the anchor does not decide
    trainer = OnlineTrainer(config, memory, tmp_path, init=TravModel(config.model).state_dict())
    assert trainer.guarded and trainer.warm_start
    assert trainer.model.local is not None and config.model.local_share == 1.0
    optimiser = torch.optim.Adam(trainer.model.local.parameters(), lr=1e-2)
    images, masks = _images_and_masks(memory.sample(8))
    for _ in range(30):
        loss = local_loss(trainer.model, images, masks, config, trainer.gen, trainer.device)
        optimiser.zero_grad()
        loss.backward()
        optimiser.step()
    assert trainer._offer("head")
    # the candidate's scores of the slice are kept as the new version's: what scoring the
    # published weights anew would give
    guard = trainer.publish_guard
    version, kept = guard._published
    assert version == trainer.board.version and kept
    _, published = trainer.board.newest(-1)
    ids = sorted(kept)
    derived, items = memory.derived_of(ids), memory.items(ids)
    features = {i: torch.from_numpy(derived[i].arrays[FEATURES]).float()[None] for i in ids}
    guard._published = (-1, {})
    fresh = guard._published_scores(published, version, ids, features, items)
    np.testing.assert_allclose(np.stack([kept[i] for i in ids]), fresh, atol=1e-6)
    good = {k: v.clone() for k, v in trainer.model.local.state_dict().items()}
    last = trainer.model.local.layers[-1]
    with torch.no_grad():
        last.weight.neg_()
        last.bias.neg_()
    assert not trainer._offer("head")
    for key, value in trainer.model.local.state_dict().items():
        assert torch.equal(value, good[key]), key  # undone
    verdicts = trainer.publish_guard.verdicts
    assert verdicts[-1].candidate < verdicts[-1].published
    memory.close()


def test_a_guarded_stream_counts_and_plots_its_verdicts(tmp_path):
    config = tiny("online.lockstep=1", "online.guard_frames=3", "model.local_weight=0")
    session = Session(config, tmp_path / "run")
    for frame in open_source(SOURCE, config, stop=24):
        session.push(frame)
    verdicts = list(session.trainer.publish_guard.verdicts)
    summary = session.close()
    guard = summary["guard"]
    assert guard["head"]["judged"] > 0 and summary["head_steps"] > 0
    assert summary["rejected_updates"] == guard["head"]["rejected"] + guard["encoder"]["rejected"]
    assert len(guard["rejected_frames"]) == summary["rejected_updates"]
    # the synthetic world has ground truth: each verdict knows the true change it made
    assert [v.frame for v in verdicts] == sorted(v.frame for v in verdicts)
    assert any(v.true_change is not None for v in verdicts)
    assert (tmp_path / "run" / "prequential.png").is_file()


def test_after_a_warm_start_a_candidate_must_also_match_the_warm_start(tmp_path):
    config = tiny(*GUARDED)
    memory, v = _separable_memory(tmp_path / "r.db", config)
    cold = OnlineTrainer(config, memory, tmp_path / "cold")
    assert cold.publish_guard.anchor is None  # from scratch there is nothing to hold to
    _set_centre(cold, v)
    warm = OnlineTrainer(config, memory, tmp_path / "warm", init=cold.model.state_dict())
    assert warm.publish_guard.anchor is not None
    guard = warm.publish_guard
    # a slow drift: each step within the tolerance of the published weights, yet below
    # the warm start's figure
    assert guard._record("head", 0.80, 0.805, None, anchor=None)
    assert not guard._record("head", 0.80, 0.805, None, anchor=0.90)
    assert guard.verdicts[-1].anchor == 0.90
    memory.close()


def test_from_scratch_the_branch_published_alone_is_not_guarded(tmp_path):
    """Its verdicts agreed with ground truth too seldom to hold updates back, and the
    newest frames it held out are trained on instead."""
    memory, _ = _separable_memory(tmp_path / "r.db", tiny(*GUARDED))
    scratch = OnlineTrainer(tiny(*GUARDED[:-1]), memory, tmp_path)
    assert not scratch.guarded and scratch.publish_guard is None
    assert memory.held_back == 0
    cells = OnlineTrainer(tiny(*GUARDED), memory, tmp_path)
    assert cells.guarded and memory.held_back == 4
    memory.close()
