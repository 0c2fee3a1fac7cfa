"""Background trainer of online learning, at two speeds (``online.adapt``, ``Adaptation``):

- head steps (fast path): what outside the encoder the published score reads: the flow g,
  the centre C_p and the prototypes on batches of cached encoder features from the replay
  memory (L_OCC and L_CE, no backbone pass), the local appearance branch on replay images;
- encoder steps (slow path): the whole network on replay images, with augmentations and the
  view loss, as offline training does.

Cached features are tagged with the encoder steps of the snapshot that computed them; a head
step trains only on features at most ``online.feature_max_age`` encoder steps behind the
published model, and after each encoder step the trainer re-encodes
``online.refresh_per_encoder_step`` frames whose features are missing or oldest.

It runs in a thread: torch releases the GIL inside its kernels, each side gets its own torch
thread count, and the thread shares the snapshot board and the replay memory without a pipe.
``lockstep`` mode instead calls ``lockstep_frame()`` from the foreground after every frame,
with a fixed number of steps per frame, so that a run does not depend on the machine's load.
"""

from __future__ import annotations

import contextlib
import copy
import logging
import threading
import time
from collections import deque
from pathlib import Path

import torch

from online_trav.config import Config
from online_trav.learning.device import resolve_device
from online_trav.learning.step import freeze_norms, local_loss, train_step
from online_trav.model import TravModel, total_loss
from online_trav.model.methods import method_of
from online_trav.online.adaptation import KINDS, Adaptation
from online_trav.online.averaging import WeightAverage
from online_trav.online.features import feature_batch, feature_record
from online_trav.online.publish_guard import PublishGuard
from online_trav.online.rollback import Rollback
from online_trav.online.run_folder import CHECKPOINT_NAME
from online_trav.online.snapshots import SnapshotBoard, SnapshotInfo
from online_trav.online.speedups import TracedFlow, adam
from online_trav.online.step_guard import FiniteSteps
from online_trav.online.trainer_checkpoint import CheckpointedTrainer, read_state
from online_trav.priority import lower_thread_priority
from replay import ReplayMemory

log = logging.getLogger(__name__)

IDLE_WAIT_S = 0.05
TIMED_STEPS = 1000  # recent step times kept per kind for the median rate


class TrainerError(RuntimeError):
    """The background trainer failed; the stream stops with this error."""


class OnlineTrainer(CheckpointedTrainer):
    def __init__(
        self,
        config: Config,
        replay: ReplayMemory,
        run_dir: Path,
        resume: bool = False,
        init: dict[str, torch.Tensor] | None = None,
    ) -> None:
        """``init``: a state dict to start from (a warm start); ``resume`` instead reloads
        the run folder's own checkpoint with its optimisers and counters. A run killed
        before its first checkpoint resumes from ``init`` (or from scratch) and keeps its
        replay memory."""
        self.config = config
        online = config.online
        self.adapt = Adaptation.of(online.adapt)
        self.replay = replay
        self.checkpoint_path = Path(run_dir) / CHECKPOINT_NAME
        torch.manual_seed(online.seed)
        state = read_state(self.checkpoint_path, resume, init is not None, len(replay))
        resumed = state is not None
        state = state or {}
        if not method_of(config.model.method).learns_online:
            raise ValueError(
                f"model.method={config.model.method} is an offline baseline: train it with"
                " online-trav train and stream it frozen with --init CKPT --no-learn"
            )
        self.device = resolve_device(online.device)
        self.model = self._open_model(init)
        self._traced_flow = TracedFlow(self.model.flow)
        # a resumed run keeps its own warm start (and learning rates), from its checkpoint
        self.warm_start = bool(state.get("warm_start", False)) if resumed else init is not None
        self.head_optimizer, self.encoder_optimizer = self._optimisers()
        self.gen = torch.Generator().manual_seed(online.seed + 1)
        self.head_steps = self.encoder_steps = self.version = self.refreshed = 0
        self.losses: dict[str, float] = {}
        self.last_kind: str | None = None  # "head" or "encoder": the step behind ``losses``
        self.step_seconds = {k: deque(maxlen=TIMED_STEPS) for k in KINDS}
        self.step_guard = FiniteSteps(online.max_nonfinite_steps, online.max_update_ratio)
        self.stopped: str | None = None  # why learning stopped (the stream goes on scoring)
        self.spent_s = dict.fromkeys(KINDS, 0.0)
        self._credit = dict.fromkeys(KINDS, 0.0)
        if resumed:
            self._resume(state)
        if resume:  # features cached by encoders newer than the weights resumed are lost
            dropped = replay.drop_derived(newer_than=self.encoder_steps)
            if dropped:
                log.warning("--resume: %d cached features of lost weights are recomputed", dropped)
        into = online.head_cluster_into_flow
        self.cluster_into_flow = into == "always" or (into == "auto" and not self.warm_start)
        self.average = self._open_average(state)
        self.publish_guard = self._open_publish_guard() if self.guarded else None
        self.board = SnapshotBoard(online.predictor_runtime, online.foreground_threads)
        self._publish()
        # what a rejected candidate goes back to
        self.rollback = Rollback(self.model, self.scoring_model) if self.publish_guard else None
        self._last_checkpoint = time.monotonic()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    def _open_model(self, init: dict[str, torch.Tensor] | None) -> TravModel:
        """The network, from ``init`` where given, its encoder frozen without encoder steps."""
        model = TravModel(self.config.model)
        if init is not None:
            model.load_state_dict(init)
        model.to(self.device)
        if not self.adapt.takes_encoder_steps:
            for p in model.encoder_parameters():
                p.requires_grad_(False)
        return model

    def _optimisers(self) -> tuple[torch.optim.Adam, torch.optim.Adam | None]:
        """Adam for the heads (the local appearance branch at ``online.local_lr``), and for
        the encoder where it is trained; a warm start's learning rates scaled down
        (``online.warm_start_lr_scale``)."""
        online = self.config.online
        scale = online.warm_start_lr_scale if self.warm_start else 1.0
        head_lr = online.head_lr if self.adapt.takes_head_steps else online.lr
        local = list(self.model.local.parameters()) if self.model.local is not None else []
        mine = {id(p) for p in local}  # in the model's order: Adam's state is by position
        groups = [{"params": [p for p in self.model.head_parameters() if id(p) not in mine]}]
        if local:
            groups.append({"params": local, "lr": online.local_lr * scale})
        heads = adam(groups, head_lr * scale)
        encoder = None
        if self.adapt.takes_encoder_steps:
            encoder = adam(self.model.encoder_parameters(), online.lr * scale)
        return heads, encoder

    def _open_average(self, state: dict) -> WeightAverage | None:
        """The running average the predictor scores with (none at ``online.average_decay``
        0: the trainer's own weights); a run resumed from a checkpoint without one starts it
        from its weights."""
        decay = self.config.online.average_decay
        average = WeightAverage(self.model, decay) if decay > 0 else None
        if average is not None and "average" in state:
            average.load_state_dict(state["average"])
        return average

    def _open_publish_guard(self) -> PublishGuard:
        """The guard on what is published; a warm start's weights (a resumed one's: those
        it resumed with) are a floor too."""
        online = self.config.online
        anchor = None
        if online.guard_anchor and self.warm_start:
            anchor = copy.deepcopy(self.scoring_model).eval().requires_grad_(False)
        return PublishGuard(self.replay, online.guard_frames, online.guard_tolerance, anchor)

    @property
    def steps(self) -> int:
        return self.head_steps + self.encoder_steps

    @property
    def scoring_model(self) -> torch.nn.Module:
        """The weights the predictor gets: the running average, or the trainer's own."""
        return self.model if self.average is None else self.average.model

    @property
    def info(self) -> SnapshotInfo:
        """What the newest published snapshot holds."""
        return self.board.info

    @property
    def ready(self) -> bool:
        """The memory holds ``online.min_frames`` beside the frames the guard holds out."""
        return len(self.replay) - self.replay.held_back >= self.config.online.min_frames

    # -- the two kinds of step -----------------------------------------------------------
    def head_step(self) -> dict[str, float] | None:
        """The parts outside the encoder that the published score reads (``fast_parts``):
        flow, centre and prototypes on cached features, the local appearance branch on a
        replay batch's images. None while neither has anything to train on."""
        if self.stopped or not self.ready or not self.adapt.takes_head_steps:
            return None
        online = self.config.online
        start = time.perf_counter()
        trains_cells, trains_local = self.fast_parts
        records = []
        if trains_cells:
            oldest = self.info.encoder_steps - online.feature_max_age
            records = self.replay.sample_derived(online.head_batch_size, oldest)
        items = self.replay.sample(online.head_batch_size) if trains_local else []
        if not records and not items:
            return None
        kept = self.step_guard.keep(self.model, self.model.is_head)
        losses = {"total": torch.zeros((), device=self.device)}
        if records:
            features, cells = (t.to(self.device) for t in feature_batch(records))
            out = self.model.heads(features, self.cluster_into_flow, self._traced_flow(features))
            losses = total_loss(out, cells, features, self.config.model, online.head_logdet_cap)
        if items:
            branch = local_loss(self.model, *_images_and_masks(items), self.config, self.gen,
                                self.device, frozen_norms=not self.branch_norms_learn)
            losses["local"], losses["total"] = branch.detach(), losses["total"] + branch
        self.head_optimizer.zero_grad(set_to_none=True)
        losses["total"].backward()
        if not self.step_guard.step(losses["total"], [self.head_optimizer], kept):
            return self._skipped("head")
        if records:  # cached features are of frames as they are
            self.model.remember(out["flow"], cells)
        if self.average is not None:
            self.average.update(self.model, "heads", self.model.is_head)
        self.head_steps += 1
        return self._finish("head", losses, start)

    @property
    def branch_norms_learn(self) -> bool:
        """Whether the local branch's BatchNorm statistics learn from the stream: from
        scratch, where they start empty; not after a warm start with
        ``online.freeze_warm_branch_norms``, where the stream's small batches would overwrite
        the statistics the branch was trained with (docs/settings.md)."""
        return not (self.warm_start and self.config.online.freeze_warm_branch_norms)

    @property
    def rejected(self) -> int:
        """Candidates the publishing guard has rejected (0 where it judges none)."""
        return self.publish_guard.rejected() if self.publish_guard is not None else 0

    @property
    def guarded(self) -> bool:
        """Whether the publishing guard judges this run: with ``online.guard_frames``, after a
        warm start or where the published score reads the cells. From scratch with the
        local branch's score alone it judged too poorly to keep (the sign of its verdicts
        agreed with ground truth's 0.53 to 0.81 of the time; docs/settings.md) and held
        good updates back."""
        return bool(self.config.online.guard_frames) and (self.warm_start or self.reads_cells)

    @property
    def reads_cells(self) -> bool:
        """Whether the published score reads the cells (``TravModel.reads_cells``)."""
        return self.model.reads_cells

    @property
    def fast_parts(self) -> tuple[bool, bool]:
        """What a head step trains: (the cell heads, the local appearance branch). Each
        only where the published score reads it (``model.local_share``: at 1 the branch's
        score alone, at 0 the cells' alone); the cell heads not while ``encoder_first``
        either. At share 1 a head step is the branch's alone, and its steps are what the
        branch's held-out figure grows with (docs/settings.md)."""
        share = self.model.cfg.local_share if self.model.local is not None else 0.0
        return self.reads_cells and not self.encoder_first, share > 0

    def encoder_step(self) -> dict[str, float] | None:
        """One whole-network step on a replay batch of images (None while the memory is too
        small); in two_speed it then refreshes a few stale cached features."""
        if self.stopped or not self.ready or self.encoder_optimizer is None:
            return None
        start = time.perf_counter()
        items = self.replay.sample(self.config.online.batch_size)
        images, masks = _images_and_masks(items)
        self.model.train()
        branch = self.model.local
        if self.config.online.freeze_batchnorm and self.adapt.two_speed:
            # the encoder's; the local branch's statistics are colours, its own rule below
            freeze_norms(self.model, keep=set(branch.modules()) if branch is not None else None)
        if branch is not None and not self.branch_norms_learn:
            freeze_norms(branch)
        kept = self.step_guard.keep(self.model)
        losses = train_step(self.model, images, masks, self.config, self.gen, self.device)
        self.encoder_optimizer.zero_grad(set_to_none=True)
        self.head_optimizer.zero_grad(set_to_none=True)
        losses["total"].backward()
        optimizers = [self.encoder_optimizer, self.head_optimizer]
        if not self.step_guard.step(losses["total"], optimizers, kept):
            return self._skipped("encoder")
        if self.average is not None:
            self.average.update(self.model, "encoder")
        self.encoder_steps += 1
        return self._finish("encoder", losses, start)

    def _skipped(self, kind: str) -> None:
        """A step skipped for non-finite numbers; after ``online.max_nonfinite_steps`` in a
        row learning stops, and the stream goes on with the last good weights."""
        if self.step_guard.exhausted and self.stopped is None:
            article = "an" if kind == "encoder" else "a"
            self.stopped = (
                f"online learning stopped: {self.step_guard.in_a_row} steps in a row (the last"
                f" {article} {kind} step) had a non-finite loss, gradient or weight or diverged;"
                f" the stream goes on scoring with model version {self.version}. Look at online.lr,"
                " online.head_lr, online.warm_start_lr_scale, online.head_logdet_cap and"
                " model.logdet_weight"
            )  # `stream` says it as an error line; the summary keeps it
        return None

    def _finish(self, kind: str, losses: dict, start: float) -> dict[str, float]:
        terms = (*self.model.method.loss_terms, "total")
        self.losses = {k: float(losses[k].detach()) for k in terms if k in losses}
        self.last_kind = kind
        if kind == "encoder" and self.adapt.two_speed:
            # a new encoder: cached features are measured against it
            if self._offer("encoder"):
                self._refresh(self.config.online.refresh_per_encoder_step)
        else:
            self._publish_if_due(self.adapt.fast_kind)
        seconds = time.perf_counter() - start
        self.step_seconds[kind].append(seconds)
        self.spent_s[kind] += seconds
        return self.losses

    def _refresh(self, count: int) -> None:
        """Re-encode the cached features of up to ``count`` frames (missing or oldest
        first) with the published model."""
        current = self.info.encoder_steps
        model = self.scoring_model
        for frame_id in self.replay.stale(current, count):
            try:
                item = self.replay.get(frame_id)
            except KeyError:  # evicted since
                continue
            _, features = model.score_with_features(item.image)
            record = feature_record(features[0].cpu().numpy(), item.mask, current)
            self.refreshed += int(self.replay.put_derived(frame_id, record))

    # -- schedules -------------------------------------------------------------------------
    @property
    def encoder_first(self) -> bool:
        """From scratch, the encoder has had fewer than ``online.encoder_first_steps``:
        heads on features of an untrained encoder can only learn where the labels lie."""
        return not self.warm_start and self.encoder_steps < self.config.online.encoder_first_steps

    def step(self) -> dict[str, float] | None:
        """One step of the kind the background schedule picks. In two_speed, where the
        published score reads the cells: an encoder step while a head step would train only
        cell heads and ``encoder_first`` holds them, or while encoder steps have had less
        than ``online.encoder_share`` of the trainer's time (or when a head step has nothing
        to train on), else a head step. Where it reads the local branch alone, head steps
        only: an encoder step trains the branch on as many views in 3 (32 channels) to 11
        (16) times a head step's time (docs/settings.md)."""
        if not self.adapt.two_speed:
            return self._fast_step()
        if not self.reads_cells:  # encoder steps would train nothing it reads but the branch
            return self.head_step()
        total = self.spent_s["head"] + self.spent_s["encoder"]
        share = self.config.online.encoder_share
        heads_wait = not any(self.fast_parts)  # the cell heads alone, while encoder_first
        if heads_wait or total == 0 or self.spent_s["encoder"] < share * total:
            return self.encoder_step() or self.head_step()
        return self.head_step() or self.encoder_step()

    def _fast_step(self) -> dict[str, float] | None:
        return self.head_step() if self.adapt.takes_head_steps else self.encoder_step()

    def lockstep_frame(self) -> None:
        """The fixed steps of one frame in lockstep: ``online.lockstep`` steps of the fast
        path (whole-network steps in full) and, in two_speed, ``online.lockstep_encoder``
        encoder steps first; fractions carry over to later frames."""
        online = self.config.online
        plan = [("head", online.lockstep or 0.0, self._fast_step)]
        if self.adapt.two_speed:
            plan.insert(0, ("encoder", online.lockstep_encoder, self.encoder_step))
        for kind, per_frame, step in plan:
            self._credit[kind] += per_frame
            while self._credit[kind] >= 1.0:
                self._credit[kind] -= 1.0
                step()

    # -- snapshots and checkpoints ---------------------------------------------------------
    def _publish(self, kind: str | None = None) -> None:
        """Post the scoring weights; after head steps (``kind`` "head") only the heads are
        copied, the encoder shared with the snapshot before (none of its weights moved)."""
        self.board.publish(
            self.scoring_model,
            SnapshotInfo(self.version, self.head_steps, self.encoder_steps),
            self.model.is_head if kind == "head" else None,
        )
        self._last_snapshot = time.monotonic()
        self._steps_at_snapshot = self.steps

    def _publish_if_due(self, kind: str) -> None:
        online = self.config.online
        now = time.monotonic()
        lockstep = online.lockstep is not None  # snapshots by step count only: reproducible
        if self.steps - self._steps_at_snapshot >= online.snapshot_every_steps or (
            not lockstep and now - self._last_snapshot >= online.snapshot_every_s
        ):
            self._offer(kind)
        if now - self._last_checkpoint >= online.checkpoint_every_s:
            self.save()

    def _offer(self, kind: str) -> bool:
        """Publish the trainer's weights if the guard passes them (``kind``: what changed
        since the last publish, the heads or the whole network); else go back to the
        weights of the last publish. Returns whether they were published."""
        if self.publish_guard is not None:
            info, published = self.board.newest(-1)
            if not self.publish_guard.judge(
                kind, self.scoring_model, published, info.version, info.encoder_steps
            ):
                self.rollback.restore(kind)
                self._last_snapshot, self._steps_at_snapshot = time.monotonic(), self.steps
                return False
        self.version += 1
        self._publish(kind)
        if self.publish_guard is not None:
            self.publish_guard.published_as(self.version)
        if self.rollback is not None:
            self.rollback.keep(kind)
        if kind == "encoder" and self.publish_guard is not None:
            self.refreshed += self.publish_guard.adopt(self.encoder_steps)
        return True

    # -- background thread ---------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="online-trainer", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        torch.set_num_threads(self.config.online.trainer_threads)
        lower_thread_priority(self.config.online.trainer_nice)
        try:
            # on a GPU the trainer queues its kernels on a stream of its own, so the
            # predictor's frames never wait behind a training step
            stream = torch.cuda.Stream(self.device) if self.device.type == "cuda" else None
            with torch.cuda.stream(stream) if stream is not None else contextlib.nullcontext():
                while not self._stop.is_set():
                    if self.step() is None:
                        self._stop.wait(IDLE_WAIT_S)
        except BaseException as exc:  # handed to the foreground by raise_if_failed
            self._error = exc

    def raise_if_failed(self) -> None:
        """The trainer thread's failure, in the foreground; an OSError (a checkpoint on a
        full disk) as it is, to be one error line naming the file."""
        if isinstance(self._error, OSError):
            raise self._error
        if self._error is not None:
            raise TrainerError(
                f"online trainer failed at step {self.steps}: "
                f"{type(self._error).__name__}: {self._error}"
            ) from self._error

    def stop(self) -> None:
        """Stop the thread (if any) and write the final checkpoint."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self.raise_if_failed()
        self.save()

    def steps_per_second(self, kind: str) -> float | None:
        """Median rate of one kind of step, from its step times."""
        times = self.step_seconds[kind]
        if not times:
            return None
        ordered = sorted(times)
        return 1.0 / ordered[len(ordered) // 2]


def _images_and_masks(items: list) -> tuple[list[torch.Tensor], list[torch.Tensor]]:
    """Stored frames as the training steps take them: 3 x H x W floats in [0, 1], masks."""
    images = [torch.from_numpy(it.image).permute(2, 0, 1).float() / 255.0 for it in items]
    return images, [torch.from_numpy(it.mask) for it in items]
