"""Background trainer of online learning: optimisation steps on batches from the replay
memory, versioned weight snapshots for the predictor, periodic checkpoints.

It runs in a thread: torch releases the GIL inside its kernels, each side gets its own
torch thread count (the foreground keeps at least one core), and a thread shares the
snapshot board and the replay memory without copying through a pipe. ``lockstep`` mode
instead calls ``step()`` from the foreground, a fixed number of times per frame, so a run
does not depend on how busy the machine is.
"""

from __future__ import annotations

import logging
import threading
import time
from pathlib import Path

import torch

from online_trav.config import Config
from online_trav.learning.averaging import WeightAverage
from online_trav.learning.checkpoint import load_checkpoint, save_checkpoint
from online_trav.learning.offline import LOSS_TERMS, train_step
from online_trav.learning.snapshots import SnapshotBoard
from online_trav.model import TravModel
from replay import ReplayMemory

log = logging.getLogger(__name__)

CHECKPOINT_NAME = "online_checkpoint.pt"
IDLE_WAIT_S = 0.05


class TrainerError(RuntimeError):
    """The background trainer failed; the stream stops with this error."""


class OnlineTrainer:
    def __init__(
        self, config: Config, replay: ReplayMemory, run_dir: Path, resume: bool = False
    ) -> None:
        self.config = config
        self.replay = replay
        self.checkpoint_path = Path(run_dir) / CHECKPOINT_NAME
        torch.manual_seed(config.online.seed)
        self.model = TravModel(config.model)
        self.optimizer = torch.optim.Adam(self.model.parameters(), lr=config.online.lr)
        self.gen = torch.Generator().manual_seed(config.online.seed + 1)
        self.steps = 0
        self.version = 0
        self.losses: dict[str, float] = {}
        self.step_seconds: list[float] = []
        state = self._resume() if resume else {}
        decay = config.online.average_decay
        # a run resumed from a checkpoint without an average starts one from its weights
        self.average = WeightAverage(self.model, decay) if decay > 0 else None
        if self.average is not None and "average" in state:
            self.average.load_state_dict(state["average"])
        self.board = SnapshotBoard()
        self.board.publish(self.scoring_model, self.version)
        self._last_snapshot = self._last_checkpoint = time.monotonic()
        self._steps_at_snapshot = self.steps
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    def _resume(self) -> dict:
        """Load weights, optimiser, step and generator; returns the checkpoint."""
        state = load_checkpoint(self.checkpoint_path)
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        self.steps, self.version = int(state["step"]), int(state["model_version"])
        self.gen.set_state(state["generator"])
        log.warning(
            "resumed online training at step %d (model version %d) from %s",
            self.steps,
            self.version,
            self.checkpoint_path,
        )
        return state

    @property
    def scoring_model(self) -> torch.nn.Module:
        """The weights the predictor gets: the running average, or the trainer's own."""
        return self.model if self.average is None else self.average.model

    @property
    def ready(self) -> bool:
        return len(self.replay) >= self.config.online.min_frames

    def step(self) -> dict[str, float] | None:
        """One optimisation step on a replay batch (None while the memory is too small)."""
        if not self.ready:
            return None
        start = time.perf_counter()
        items = self.replay.sample(self.config.online.batch_size)
        images = [torch.from_numpy(it.image).permute(2, 0, 1).float() / 255.0 for it in items]
        masks = [torch.from_numpy(it.mask) for it in items]
        self.model.train()
        losses = train_step(self.model, images, masks, self.config, self.gen, torch.device("cpu"))
        self.optimizer.zero_grad(set_to_none=True)
        losses["total"].backward()
        self.optimizer.step()
        if self.average is not None:
            self.average.update(self.model)
        self.steps += 1
        self.losses = {k: float(losses[k].detach()) for k in (*LOSS_TERMS, "total")}
        self.step_seconds.append(time.perf_counter() - start)
        self._publish_if_due()
        return self.losses

    def _publish_if_due(self) -> None:
        online = self.config.online
        now = time.monotonic()
        lockstep = online.lockstep is not None  # snapshots by step count only: reproducible
        if self.steps - self._steps_at_snapshot >= online.snapshot_every_steps or (
            not lockstep and now - self._last_snapshot >= online.snapshot_every_s
        ):
            self.version += 1
            self.board.publish(self.scoring_model, self.version)
            self._last_snapshot, self._steps_at_snapshot = now, self.steps
        if now - self._last_checkpoint >= online.checkpoint_every_s:
            self.save()

    def save(self) -> None:
        save_checkpoint(
            self.checkpoint_path,
            self.model,
            self.config,
            step=self.steps,
            model_version=self.version,
            optimizer=self.optimizer.state_dict(),
            generator=self.gen.get_state(),
            **({"average": self.average.state_dict()} if self.average is not None else {}),
        )
        self._last_checkpoint = time.monotonic()

    # -- background thread ---------------------------------------------------------------
    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="online-trainer", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        torch.set_num_threads(self.config.online.trainer_threads)
        try:
            while not self._stop.is_set():
                if self.step() is None:
                    self._stop.wait(IDLE_WAIT_S)
        except BaseException as exc:  # handed to the foreground by raise_if_failed
            self._error = exc

    def raise_if_failed(self) -> None:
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

    def steps_per_second(self) -> float | None:
        if not self.step_seconds:
            return None
        ordered = sorted(self.step_seconds)
        return 1.0 / ordered[len(ordered) // 2]
