"""The live session a vehicle driver pushes frames into: ``push(frame) -> prediction``.

It owns odometry, the labeler, the replay memory, the background trainer and the
predictor (and the viewer when one is given); ``online-trav stream`` is a thin loop over
it. The order inside ``push`` is the prequential contract: the frame is scored first, with
the newest published weights, and only then can its label (which needs the future anyway)
reach the replay memory.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
import torch

from online_trav.config import Config
from online_trav.eval import prequential_state
from online_trav.eval.prequential import Prequential
from online_trav.files import read_json, write_json
from online_trav.frames import Frame, LabeledFrame
from online_trav.labeling import corridor
from online_trav.labeling.labeler import Labeler
from online_trav.learning.checkpoint import init_weights, resume_config, resume_model_file
from online_trav.learning.device import resolve_device
from online_trav.mapping import GroundTruthOnGround, TraversabilityMap
from online_trav.model import TravModel
from online_trav.odometry import Odometry
from online_trav.online.features import relabel
from online_trav.online.predictor import Predictor
from online_trav.online.records import InFlight, Prediction
from online_trav.online.rehearsal import rehearse
from online_trav.online.replay_writer import ReplayWriter
from online_trav.online.run_folder import CHECKPOINT_NAME, MODEL_NAME, REPLAY_NAME, SUMMARY_NAME
from online_trav.online.snapshots import SnapshotBoard, SnapshotInfo
from online_trav.online.stats import SessionStats
from online_trav.online.summary import (
    prequential_figures,
    stream_figures,
    trainer_figures,
    with_sessions,
)
from online_trav.online.trainer import OnlineTrainer
from online_trav.online.worker import OrderedWorker
from online_trav.stub_viewer import NoViewer
from replay import ReplayMemory

if TYPE_CHECKING:
    from online_trav.viz import Viewer


class Session:
    """One drive (or the continuation of one, with ``resume``) of a vehicle.

    ``init`` starts the model from a checkpoint of ``online-trav train`` or of an earlier
    online run (the weights it scored with); with ``learn=False`` that model scores every
    frame frozen. ``realtime`` says the frames come on the sensor clock, which decides the
    ``auto`` pacing settings (``OnlineConfig.paced``). ``viewer``: a ``viz.Viewer``, or
    nothing shown. ``ground_truth``: what is traversable on the ground
    (``Source.ground_truth_on_ground``), for the grid's figures in the summary."""

    def __init__(
        self,
        config: Config,
        run_dir: Path | None = None,
        viewer: Viewer | NoViewer | None = None,
        learn: bool = True,
        resume: bool = False,
        init: Path | None = None,
        realtime: bool = False,
        ground_truth: GroundTruthOnGround | None = None,
    ) -> None:
        if learn and run_dir is None:
            raise ValueError("online learning needs a run folder (--out RUN)")
        self.run_dir = Path(run_dir) if run_dir is not None else None
        config, weights = _session_config(config, self.run_dir, resume, init, realtime)
        # every session's summary stays in the run's summary.json (``sessions``)
        self._earlier: dict | None = None
        if resume and (self.run_dir / SUMMARY_NAME).is_file():
            self._earlier = read_json(self.run_dir / SUMMARY_NAME)
        self.config = config
        self.init = None if init is None else str(init)
        self.rehearsed = 0  # frames of online.rehearse_labels stored in the replay memory
        self.viewer = viewer or NoViewer()
        self.learn = learn
        background = config.online.background_bookkeeping and config.online.lockstep is None
        # on the odometry thread, KISS-ICP (which keeps the GIL) registers in a process
        nice = config.online.background_nice
        self.odometry = Odometry(config.odometry, child_process=background, nice=nice)
        shown = self.viewer.enabled
        # provisional labels are for the replay memory (and the viewer): not for --no-learn
        self.labeler = Labeler(
            config, detail=shown, provisional=learn or shown, stride=config.labeling.stride
        )
        self._open_prequential(resume)
        self.map: TraversabilityMap | None = None  # the grid around the vehicle (mapping)
        if config.mapping.enabled:
            self.map = TraversabilityMap(
                config.mapping, config.vehicle.ground_z, ground_truth, config.evaluation.bins
            )
        self.stats = SessionStats()
        self.settled: Callable[[InFlight], None] | None = None
        """Called with each frame once its bookkeeping is done (its pose, and the grid with
        its points in it): what a ROS 2 node publishes then. On the bookkeeping thread
        where there is one."""
        self._started = time.perf_counter()
        self.replay: ReplayMemory | None = None
        self.trainer: OnlineTrainer | None = None
        self.predictor: Predictor | None = None
        self.writer: ReplayWriter | None = None
        self.training_start: int | None = None  # the frame after which the trainer stepped
        self._odometer: OrderedWorker | None = None
        self._bookkeeper: OrderedWorker | None = None
        if background:
            # two stages: KISS-ICP (in its process) registers a scan while the bookkeeping
            # thread labels and stores the frames before it
            queued = config.online.bookkeeping_queue
            self._odometer = OrderedWorker("odometry", queued, nice)
            self._bookkeeper = OrderedWorker("bookkeeping", queued, nice)
        torch.set_num_threads(config.online.foreground_threads)
        if learn:
            self._open_learning(resume, weights)
        elif weights is not None:
            self.predictor = Predictor(
                _frozen_board(config, weights), config.online.traced_predictor
            )

    def _open_prequential(self, resume: bool) -> None:
        """The prequential figures: new, or with ``--resume`` those of the sessions before
        and the last frame they counted."""
        self.prequential = Prequential(self.config)
        self._counted_up_to: int | None = None
        run_dir = self.run_dir
        state = run_dir / prequential_state.STATE_NAME if run_dir is not None else None
        if resume and state is not None and state.is_file():
            self.prequential = prequential_state.load(self.config, state)
            self._counted_up_to = prequential_state.last_frame(self.prequential)

    def _open_learning(self, resume: bool, weights: dict | None) -> None:
        """The replay memory, the background trainer and the predictor of its snapshots."""
        config, rc = self.config, self.config.replay
        self.replay = ReplayMemory(
            self.run_dir / REPLAY_NAME,
            rc.capacity_frames,
            int(rc.capacity_mb * 2**20),
            rc.policy,
            rc.recent_ratio,
            rc.recent_window,
            rc.seed,
            rederive=relabel,  # a final label keeps the provisional one's features
        )
        if not (self.run_dir / MODEL_NAME).exists():
            write_json(self.run_dir / MODEL_NAME, config.model.model_dump(mode="json"))
        if config.online.rehearse_labels and not resume:  # a resumed memory holds them
            self.rehearsed = rehearse(self.replay, config.online.rehearse_labels, config.model)
        self.trainer = OnlineTrainer(config, self.replay, self.run_dir, resume=resume, init=weights)
        # the cells' head steps train on the features the predictor kept; a score that
        # reads no cells runs no encoder, and no head step wants them
        fast_path = self.trainer.adapt.takes_head_steps and self.trainer.reads_cells
        self.writer = ReplayWriter(self.replay, config.model, fast_path, self.trainer.publish_guard)
        self.predictor = Predictor(self.trainer.board, config.online.traced_predictor)
        if config.online.lockstep is None:
            self.trainer.start()

    # -- per frame -----------------------------------------------------------------------
    def warm_up(self, frame: Frame) -> None:
        """Ready the predictor for frames like this one (its traced graph: about 1 s for the
        default model) before the sensor clock runs; a vehicle calls it with its first
        frame and then pushes that frame. Without it the first push pays for it."""
        if self.predictor is not None and frame.image is not None:
            self.predictor.warm_up(frame.image)

    def push(self, frame: Frame, predict: bool = True) -> Prediction:
        """Score the frame, then odometry, labels, replay; ``predict=False`` skips scoring
        (a stale frame in real-time mode) but still labels it. With background
        bookkeeping the frame is handed on once scored, and the returned prediction has
        no pose and no label count (they come later, on the bookkeeping thread)."""
        start = mark = time.perf_counter()
        stats = self.stats
        if stats.first_push is None:
            stats.first_push = start
        stats.last_push = start
        if self.trainer is not None:
            self.trainer.raise_if_failed()
            if self.trainer.publish_guard is not None:  # where the guard's verdicts fall
                self.trainer.publish_guard.frame_index = frame.index
        scored = None
        if self.predictor is not None and frame.image is not None:
            if predict:
                scored = self.predictor.predict(frame.image)
            else:
                stats.unscored.append(frame.index)
        latency = (time.perf_counter() - start) * 1e3 if scored is not None else None
        stats.lap("predict", mark)
        flight = InFlight(frame, scored, latency, start)
        pose, labeled = None, 0  # with background bookkeeping they come later
        if self._odometer is not None:
            self._odometer.submit(self._locate, flight)
        else:
            self._pose(flight)
            pose, labeled = flight.pose, self._settle(flight)
        stats.lap("total", start)
        info = scored.info if scored is not None else None
        score = scored.score if scored is not None else None
        version = info.version if info is not None else None
        return Prediction(frame.index, score, version, pose, latency, labeled, info)

    def drain(self) -> None:
        """Wait until the bookkeeping of every frame pushed so far is done (with background
        bookkeeping: its pose, labels and replay inserts)."""
        for worker in (self._odometer, self._bookkeeper):  # the odometer feeds the other
            if worker is not None:
                worker.join()

    def _locate(self, flight: InFlight) -> None:
        """The odometry thread: the frame's pose, then the rest to the bookkeeping thread."""
        self._pose(flight)
        self._bookkeeper.submit(self._settle, flight)

    def _pose(self, flight: InFlight) -> None:
        """Odometry: the frame's pose and the milliseconds it took, into ``flight``."""
        began = time.perf_counter()
        flight.pose = self.odometry.update(flight.frame)
        flight.odometry_ms = (self.stats.lap("odometry", began) - began) * 1e3

    def _settle(self, flight: InFlight) -> int:
        """Labels, replay inserts, counters and viewer of a posed frame: the work that need
        not hold up the next score. Returns the frames labeled."""
        stats, frame, scored = self.stats, flight.frame, flight.scored
        mark = began = time.perf_counter()
        if self.predictor is None:  # without a model the output is the pose
            flight.latency_ms = (mark - flight.pushed) * 1e3
        if scored is not None and frame.gt_mask is not None and self._uncounted(frame.index):
            self.prequential.add(  # prequential: off the score path
                frame.index, frame.condition, scored.score, frame.gt_mask, scored.info.version
            )
            every = self.config.online.eval_save_every
            if every and len(self.prequential.series) % every == 0:
                self._save_prequential()
        mark = stats.lap("evaluate", mark)
        if self.map is not None:
            score = scored.score if scored is not None else None
            flight.points = self.map.update(frame, score, flight.pose)
            mark = stats.lap("mapping", mark)
        if scored is not None and self.writer is not None:
            self.writer.scored(frame.index, scored)
        labeled = self._labels(frame, flight.pose)
        mark = stats.lap("labeling", mark)
        self._remember(labeled)
        mark = stats.lap("replay", mark)
        if self.trainer is not None and self.config.online.lockstep is not None:
            self.trainer.lockstep_frame()
            mark = stats.lap("lockstep", mark)
        if self.training_start is None and self.trainer is not None and self.trainer.steps:
            self.training_start = frame.index
        stats.count(frame, flight.pose, flight.latency_ms, labeled)
        self._show(flight, labeled)
        end = stats.lap("viewer", mark)
        if self.settled is not None:
            self.settled(flight)
        stats.record("bookkeeping", flight.odometry_ms + (end - began) * 1e3)  # work, not waits
        stats.settle_ms.append((end - flight.pushed) * 1e3)
        return sum(not item.provisional for item in labeled)

    def _uncounted(self, index: int) -> bool:
        """Whether frame ``index`` is new to the figures (a resumed run scores again the
        frames after its last stored label, some of which an earlier session counted)."""
        return self._counted_up_to is None or index > self._counted_up_to

    def _save_prequential(self) -> None:
        if self.run_dir is not None and self.prequential.segments:
            self.run_dir.mkdir(parents=True, exist_ok=True)  # a --no-learn run makes it late
            prequential_state.save(self.prequential, self.run_dir / prequential_state.STATE_NAME)

    def _labels(self, frame: Frame, pose: np.ndarray | None) -> list[LabeledFrame]:
        """LiDAR labels once the horizon is driven; image-only frames get corridor labels."""
        if frame.has_scan:
            return self.labeler.push(frame, pose)
        if frame.image is None:
            return []
        return [corridor.label_frame(frame, self.config.corridor)]

    def _remember(self, labeled: list[LabeledFrame]) -> None:
        if self.writer is not None:
            self.writer.remember(labeled)

    def _show(self, flight: InFlight, labeled: list[LabeledFrame]) -> None:
        viewer, frame = self.viewer, flight.frame
        if not viewer.enabled:  # nobody watches: the figures below need not be gathered
            return
        viewer.log_frame(frame, flight.pose)
        viewer.log_ground_truth(frame)
        for item in labeled:
            viewer.log_label(item)
        if flight.scored is not None:
            viewer.log_prediction(frame, flight.scored.score, self.config.viz.score_threshold)
        if self.map is not None and flight.points is not None:
            viewer.log_scored_points(frame, flight.points)
            every = self.config.viz.grid_every
            if every and self.map.frames % every == 1 % every:  # the first, then every Nth
                ground = flight.pose[2, 3] + self.config.vehicle.ground_z
                viewer.log_grid(frame, self.map.grid, ground)
        scalars = {"latency_ms": flight.latency_ms}
        if self.trainer is not None:
            kind = self.trainer.last_kind
            scalars |= {f"loss/{kind}/{k}": v for k, v in self.trainer.losses.items()}
            scalars |= {
                "replay_frames": len(self.replay),
                "trainer/head_steps": self.trainer.head_steps,
                "trainer/encoder_steps": self.trainer.encoder_steps,
                "trainer/rejected": self.trainer.rejected,
            }
        if flight.scored is not None:  # which path made the weights that scored this frame
            info = flight.scored.info
            scalars |= {
                "model/version": info.version,
                "model/head_steps": info.head_steps,
                "model/encoder_steps": info.encoder_steps,
            }
        running = self.prequential.latest(frame.index)
        if running is not None:  # the running window's figures, up to this frame
            scalars |= {
                "prequential/auroc": running["auroc"],
                "prequential/within_row_auroc": running["within_row_auroc"],
                "prequential/position_free_auroc": running["position_free_auroc"],
                "prequential/row_prior_auroc": running["reference_auroc"],
            }
        viewer.log_scalars(frame, scalars)

    def progress(self, prediction: Prediction) -> dict[str, str]:
        """A few live figures for a progress bar: latency, model version, running AUROC,
        within-row and position-free AUROC."""
        shown = {"ms": "-" if prediction.latency_ms is None else f"{prediction.latency_ms:.0f}"}
        if self.trainer is not None:
            shown |= {
                "v": str(prediction.model_version),
                "head": str(self.trainer.head_steps),
                "enc": str(self.trainer.encoder_steps),
            }
        running = self.prequential.latest(prediction.index) or {}
        for key, name in (
            ("auroc", "auroc"),
            ("within_row_auroc", "in-row"),
            ("position_free_auroc", "pos-free"),
        ):
            if running.get(key):
                shown[name] = f"{running[key]:.3f}"
        return shown

    # -- end -----------------------------------------------------------------------------
    def close(self, extra: dict | None = None) -> dict:
        """Label what the buffer still holds, stop the trainer with a final checkpoint, close
        the replay memory and the viewer; returns the summary (with ``extra`` merged in),
        also written to the run folder's summary.json."""
        try:
            try:
                for worker in (self._odometer, self._bookkeeper):  # their frames come first
                    if worker is not None:
                        worker.close()
                self._save_prequential()  # before the flush stores the last labels
                flushed = self.labeler.flush()
                self._remember(flushed)
                self.stats.labeled += len(flushed)
                for item in flushed:  # the last horizon's labels belong in the recording
                    self.viewer.log_label(item)
            finally:  # the trainer is stopped before the replay memory under it closes
                if self.trainer is not None:
                    self.trainer.stop()
        finally:
            if self.map is not None:
                self.map.close()  # the cells still in the grid count in its figures
            if self.replay is not None:
                self.stats.replay_frames = len(self.replay)
                self.replay.close()
            self.viewer.close()
            self.odometry.close()
        summary = with_sessions({**self.summary(), **(extra or {})}, self._earlier)
        if self.run_dir is not None:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            write_json(self.run_dir / SUMMARY_NAME, summary)
        return summary

    def summary(self) -> dict:
        wall = time.perf_counter() - self._started
        out = stream_figures(self.stats, self.odometry, self.labeler, wall)
        out |= {
            "init": self.init,
            "rehearsed_frames": self.rehearsed,
            "training_start": self.training_start,
        }
        if self.trainer is not None:
            out |= trainer_figures(self.trainer, self.stats)
        if self.map is not None:
            out["grid"] = self.map.summary()
        if self.prequential.segments:
            rejected = out.get("guard", {}).get("rejected_frames")
            out |= prequential_figures(
                self.prequential, self.run_dir, self.training_start, rejected
            )
        return out


def _session_config(
    config: Config, run_dir: Path | None, resume: bool, init: Path | None, realtime: bool
) -> tuple[Config, dict | None]:
    """The session's settings and starting weights: those of ``init`` (its model section
    with them), or with ``resume`` the run's own model section; paced for ``realtime``."""
    checkpoint = run_dir / CHECKPOINT_NAME if run_dir is not None else None
    resumed = resume and checkpoint.is_file()
    if resumed and init is not None:
        raise ValueError("--resume continues a run's own weights; leave out --init")
    weights = None
    if init is not None:
        weights, config = init_weights(config, Path(init))
    if resumed:
        config = resume_config(config, checkpoint)
    elif resume and (run_dir / MODEL_NAME).is_file():
        config = resume_model_file(config, run_dir / MODEL_NAME)
    return config.model_copy(update={"online": config.online.paced(realtime)}), weights


def _frozen_board(config: Config, weights: dict) -> SnapshotBoard:
    """A board holding one model that never changes: the frozen, init-only predictor."""
    model = TravModel(config.model)
    model.load_state_dict(weights)
    model.to(resolve_device(config.online.device))
    board = SnapshotBoard(config.online.predictor_runtime, config.online.foreground_threads)
    board.publish(model, SnapshotInfo())
    return board
