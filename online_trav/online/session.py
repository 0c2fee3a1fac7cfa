"""The live session a vehicle driver pushes frames into: ``push(frame) -> prediction``.

It owns odometry, the labeler, the replay memory, the background trainer and the
predictor (and the viewer when one is given); ``online-trav stream`` is a thin loop over
it. The order inside ``push`` is the prequential contract: the frame is scored first, with
the newest published weights, and only then can its label (which needs the future anyway)
reach the replay memory.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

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
from online_trav.model import TravModel
from online_trav.model.preprocess import mask_at, to_working_size
from online_trav.odometry import Odometry
from online_trav.online.features import CELLS, feature_record, grid_cells, relabel
from online_trav.online.predictor import Predictor, Scored
from online_trav.online.snapshots import SnapshotBoard, SnapshotInfo
from online_trav.online.trainer import CHECKPOINT_NAME, OnlineTrainer
from online_trav.online.worker import OrderedWorker
from online_trav.viz import Viewer, log_ground_truth, log_label, log_prediction, log_scalars
from replay import ReplayItem, ReplayMemory

REPLAY_NAME = "replay.db"
PLOT_NAME = "prequential.png"
MODEL_NAME = "model.json"  # the run's model section: its frames and features are of it
SUMMARY_NAME = "summary.json"


@dataclass
class Prediction:
    """What the session made of one pushed frame."""

    index: int
    score: np.ndarray | None
    model_version: int | None
    pose: np.ndarray | None
    latency_ms: float | None
    labeled: int = 0
    snapshot: SnapshotInfo | None = None  # head and encoder steps behind the score


@dataclass
class SessionStats:
    frames: int = 0
    posed: int = 0
    labeled: int = 0
    """Final labels (the full horizon, or what the end of the stream left)."""
    provisional_labels: int = 0
    """Provisional labels (``labeling.provisional_horizon``), each replaced by a final one."""
    unscored: list[int] = field(default_factory=list)
    """Indices of the frames not scored (stale in real time), for diagnosis."""
    replay_frames: int = 0
    distance_m: float = 0.0
    first_time: float | None = None
    last_time: float | None = None
    latencies_ms: list[float] = field(default_factory=list)
    settle_ms: list[float] = field(default_factory=list)
    """Per frame, from push to the end of its bookkeeping (queue wait included)."""
    first_push: float | None = None
    last_push: float | None = None
    stage_ms: dict[str, list[float]] = field(default_factory=dict)
    """Time per frame of each stage (predict, evaluate, odometry, labeling, replay, viewer,
    bookkeeping, total): what real time is spent on."""

    @property
    def skipped_predictions(self) -> int:
        return len(self.unscored)

    def lap(self, stage: str, since: float) -> float:
        """Record the time of ``stage`` that began at ``since``; returns now."""
        now = time.perf_counter()
        self.record(stage, (now - since) * 1e3)
        return now

    def record(self, stage: str, ms: float) -> None:
        self.stage_ms.setdefault(stage, []).append(ms)


class Session:
    """One drive (or the continuation of one, with ``resume``) of a vehicle.

    ``init`` starts the model from a checkpoint of ``online-trav train`` or of an earlier
    online run (the weights it scored with); with ``learn=False`` that model scores every
    frame frozen. ``realtime`` says the frames come on the sensor clock, which decides the
    ``auto`` pacing settings (``OnlineConfig.paced``)."""

    def __init__(
        self,
        config: Config,
        run_dir: Path | None = None,
        viewer: Viewer | None = None,
        learn: bool = True,
        resume: bool = False,
        init: Path | None = None,
        realtime: bool = False,
    ) -> None:
        if learn and run_dir is None:
            raise ValueError("online learning needs a run folder (--out RUN)")
        checkpoint = Path(run_dir) / CHECKPOINT_NAME if run_dir is not None else None
        resumed = resume and checkpoint.is_file()
        if resumed and init is not None:
            raise ValueError("--resume continues a run's own weights; leave out --init")
        weights = None
        if init is not None:
            weights, config = init_weights(config, Path(init))
        if resumed:
            config = resume_config(config, checkpoint)
        elif resume and (Path(run_dir) / MODEL_NAME).is_file():
            config = resume_model_file(config, Path(run_dir) / MODEL_NAME)
        # every session's summary stays in the run's summary.json (``sessions``)
        self._earlier: dict | None = None
        if resume and (Path(run_dir) / SUMMARY_NAME).is_file():
            self._earlier = read_json(Path(run_dir) / SUMMARY_NAME)
        config = config.model_copy(update={"online": config.online.paced(realtime)})
        self.config = config
        self.init = None if init is None else str(init)
        self.run_dir = Path(run_dir) if run_dir is not None else None
        self.viewer = viewer
        self.learn = learn
        background = config.online.background_bookkeeping and config.online.lockstep is None
        # on the odometry thread, KISS-ICP (which keeps the GIL) registers in a process
        nice = config.online.background_nice
        self.odometry = Odometry(config.odometry, child_process=background, nice=nice)
        shown = viewer is not None and viewer.enabled
        # provisional labels are for the replay memory (and the viewer): not for --no-learn
        self.labeler = Labeler(
            config, detail=shown, provisional=learn or shown, stride=config.labeling.stride
        )
        self.prequential = Prequential(config)
        # --resume: the figures of the sessions before, and the last frame they counted
        self._counted_up_to: int | None = None
        state = Path(run_dir) / prequential_state.STATE_NAME if run_dir is not None else None
        if resume and state is not None and state.is_file():
            self.prequential = prequential_state.load(config, state)
            self._counted_up_to = prequential_state.last_frame(self.prequential)
        self.stats = SessionStats()
        self._last_position: np.ndarray | None = None
        self._started = time.perf_counter()
        self.replay: ReplayMemory | None = None
        self.trainer: OnlineTrainer | None = None
        self.predictor: Predictor | None = None
        # features of scored frames, kept until their label exists (fast path only)
        self._cache_features = learn and config.online.adapt != "full"
        self._pending: dict[int, Scored] = {}
        # frames offered to the replay memory with a provisional label, until their final one
        self._provisional: set[int] = set()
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
            rc = config.replay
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
            self.trainer = OnlineTrainer(
                config, self.replay, self.run_dir, resume=resume, init=weights
            )
            self.predictor = Predictor(self.trainer.board, config.online.traced_predictor)
            if config.online.lockstep is None:
                self.trainer.start()
        elif weights is not None:
            self.predictor = Predictor(
                _frozen_board(config, weights), config.online.traced_predictor
            )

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
        if self.stats.first_push is None:
            self.stats.first_push = start
        self.stats.last_push = start
        score = version = None
        if self.trainer is not None:
            self.trainer.raise_if_failed()
            if self.trainer.holdout is not None:  # where the guard's verdicts fall
                self.trainer.holdout.frame_index = frame.index
        scored = None
        if self.predictor is not None and frame.image is not None:
            if predict:
                scored = self.predictor.predict(frame.image)
                score, version = scored.score, scored.info.version
            else:
                self.stats.unscored.append(frame.index)
        latency = (time.perf_counter() - start) * 1e3 if score is not None else None
        stats = self.stats
        stats.lap("predict", mark)
        info = scored.info if scored is not None else None
        if self._odometer is not None:
            self._odometer.submit(self._locate, frame, scored, latency, start)
            stats.lap("total", start)
            return Prediction(frame.index, score, version, None, latency, 0, info)
        pose, labeled = self._bookkeep(frame, scored, latency, start)
        stats.lap("total", start)
        return Prediction(frame.index, score, version, pose, latency, labeled, info)

    def _bookkeep(
        self, frame: Frame, scored: Scored | None, latency: float | None, start: float
    ) -> tuple[np.ndarray | None, int]:
        """Inline: odometry, then the rest of ``_settle``. Returns the pose and the frames
        labeled."""
        pose, odometry_ms = self._pose(frame)
        return pose, self._settle(frame, pose, scored, latency, start, odometry_ms)

    def _locate(
        self, frame: Frame, scored: Scored | None, latency: float | None, start: float
    ) -> None:
        """The odometry thread: the frame's pose, then the rest to the bookkeeping thread."""
        pose, odometry_ms = self._pose(frame)
        self._bookkeeper.submit(self._settle, frame, pose, scored, latency, start, odometry_ms)

    def _pose(self, frame: Frame) -> tuple[np.ndarray | None, float]:
        """The frame's pose and the milliseconds odometry took."""
        began = time.perf_counter()
        pose = self.odometry.update(frame)
        return pose, (self.stats.lap("odometry", began) - began) * 1e3

    def _settle(
        self,
        frame: Frame,
        pose: np.ndarray | None,
        scored: Scored | None,
        latency: float | None,
        start: float,
        odometry_ms: float,
    ) -> int:
        """Labels, replay inserts, counters and viewer of a posed frame: the work that need
        not hold up the next score. Returns the frames labeled."""
        stats = self.stats
        mark = began = time.perf_counter()
        if self.predictor is None:  # without a model the output is the pose
            latency = (mark - start) * 1e3
        if scored is not None and frame.gt_mask is not None and self._uncounted(frame.index):
            self.prequential.add(  # prequential: off the score path
                frame.index, frame.condition, scored.score, frame.gt_mask, scored.info.version
            )
            every = self.config.online.eval_save_every
            if every and len(self.prequential.series) % every == 0:
                self._save_prequential()
        mark = stats.lap("evaluate", mark)
        if scored is not None and self._cache_features:
            self._pending[frame.index] = scored
        labeled = self._labels(frame, pose)
        mark = stats.lap("labeling", mark)
        self._remember(labeled)
        mark = stats.lap("replay", mark)
        if self.trainer is not None and self.config.online.lockstep is not None:
            self.trainer.lockstep_frame()
            mark = stats.lap("lockstep", mark)
        if self.training_start is None and self.trainer is not None and self.trainer.steps:
            self.training_start = frame.index
        self._count(frame, pose, latency, labeled)
        score = scored.score if scored is not None else None
        self._show(frame, pose, score, labeled, latency, scored.info if scored else None)
        end = stats.lap("viewer", mark)
        stats.record("bookkeeping", odometry_ms + (end - began) * 1e3)  # work, not waits
        stats.settle_ms.append((end - start) * 1e3)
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
        """Labeled frames into the replay memory, at the model's working size. A frame's
        cached features go in with its first label (provisional when there is one); its
        final label replaces the provisional one and keeps them, with its own cells."""
        if self.replay is None:
            return
        model = self.config.model
        for item in labeled:
            frame = item.frame
            image, mask = to_working_size(
                frame.image, item.pu_mask, model.image_height, model.output_stride
            )
            scored = self._pending.pop(frame.index, None)
            derived = None
            if scored is not None:
                derived = feature_record(scored.features, mask, scored.info.encoder_steps)
            frame_id = self.replay.insert(
                ReplayItem(
                    image=image,
                    mask=mask,
                    time=frame.time,
                    pose=item.pose,
                    sequence=frame.sequence,
                    condition=frame.condition,
                    frame_index=frame.index,
                    derived=derived,
                    provisional=item.provisional,
                ),
                # offered once already: what the memory did with it then stands
                replace_only=not item.provisional and frame.index in self._provisional,
            )
            if item.provisional:
                self._provisional.add(frame.index)
            else:
                self._provisional.discard(frame.index)
            self._remember_truth(frame_id, frame, derived, mask.shape)
        if labeled:  # frames the labeler passed over never get a label
            newest = labeled[-1].frame.index
            for index in [i for i in self._pending if i < newest]:
                del self._pending[index]

    def _remember_truth(
        self, frame_id: int | None, frame: Frame, derived, size: tuple[int, int]
    ) -> None:
        """A stored frame's ground truth at the feature grid, for the guard to measure how
        its verdicts track the true figures (sources with ground truth only); ``size``: the
        working size the frame was stored at."""
        guard = self.trainer.holdout if self.trainer is not None else None
        if guard is None or frame_id is None or frame.gt_mask is None or derived is None:
            return
        gt = mask_at(frame.gt_mask, size)
        guard.remember_truth(frame_id, grid_cells(gt, derived.arrays[CELLS].shape))

    def _count(
        self,
        frame: Frame,
        pose: np.ndarray | None,
        latency: float | None,
        labeled: list[LabeledFrame],
    ) -> None:
        stats = self.stats
        stats.frames += 1
        provisional = sum(item.provisional for item in labeled)
        stats.labeled += len(labeled) - provisional
        stats.provisional_labels += provisional
        stats.first_time = frame.time if stats.first_time is None else stats.first_time
        stats.last_time = frame.time
        if latency is not None:  # frames not scored (stale in real time) have no latency
            stats.latencies_ms.append(latency)
        if pose is not None:
            stats.posed += 1
            if self._last_position is not None:
                stats.distance_m += float(np.linalg.norm(pose[:3, 3] - self._last_position))
            self._last_position = pose[:3, 3].copy()

    def _show(
        self,
        frame: Frame,
        pose,
        score,
        labeled: list[LabeledFrame],
        latency: float | None,
        info: SnapshotInfo | None,
    ) -> None:
        viewer = self.viewer
        if viewer is None or not viewer.enabled:
            return
        viewer.log_frame(frame, pose)
        log_ground_truth(viewer, frame)
        for item in labeled:
            log_label(viewer, item)
        if score is not None:
            log_prediction(viewer, frame, score, self.config.viz.score_threshold)
        scalars = {"latency_ms": latency}
        if self.trainer is not None:
            kind = self.trainer.last_kind
            scalars |= {f"loss/{kind}/{k}": v for k, v in self.trainer.losses.items()}
            scalars |= {
                "replay_frames": len(self.replay),
                "trainer/head_steps": self.trainer.head_steps,
                "trainer/encoder_steps": self.trainer.encoder_steps,
            }
        if info is not None:  # which path made the weights that scored this frame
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
                "prequential/row_prior_auroc": running["reference_auroc"],
            }
        log_scalars(viewer, frame, scalars)

    def progress(self, prediction: Prediction) -> dict[str, str]:
        """A few live figures for a progress bar: latency, model version, running AUROC
        and within-row AUROC."""
        shown = {"ms": "-" if prediction.latency_ms is None else f"{prediction.latency_ms:.0f}"}
        if self.trainer is not None:
            shown |= {
                "v": str(prediction.model_version),
                "head": str(self.trainer.head_steps),
                "enc": str(self.trainer.encoder_steps),
            }
        running = self.prequential.latest(prediction.index) or {}
        for key, name in (("auroc", "auroc"), ("within_row_auroc", "in-row")):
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
                if self.viewer is not None and self.viewer.enabled:
                    for item in flushed:  # the last horizon's labels belong in the recording
                        log_label(self.viewer, item)
            finally:  # the trainer is stopped before the replay memory under it closes
                if self.trainer is not None:
                    self.trainer.stop()
        finally:
            if self.replay is not None:
                self.stats.replay_frames = len(self.replay)
                self.replay.close()
            if self.viewer is not None:
                self.viewer.close()
            self.odometry.close()
        summary = with_sessions({**self.summary(), **(extra or {})}, self._earlier)
        if self.run_dir is not None:
            self.run_dir.mkdir(parents=True, exist_ok=True)
            write_json(self.run_dir / SUMMARY_NAME, summary)
        return summary

    def summary(self) -> dict:
        stats = self.stats
        wall = time.perf_counter() - self._started
        sensor = (stats.last_time - stats.first_time) if stats.frames > 1 else 0.0
        # first to last frame taken in: start-up and the end-of-stream flush are not part
        # of keeping up, and with them no paced stream could reach 1
        streamed = (stats.last_push - stats.first_push) if stats.frames > 1 else 0.0
        lat = np.array(stats.latencies_ms) if stats.latencies_ms else np.zeros(1)
        settle = np.array(stats.settle_ms) if stats.settle_ms else np.zeros(1)
        final = self.odometry.icp.last_pose
        out = {
            "frames": stats.frames,
            "posed": stats.posed,
            "labeled": stats.labeled,
            "provisional_labels": stats.provisional_labels,
            "skipped_predictions": stats.skipped_predictions,
            "skipped_prediction_frames": index_runs(stats.unscored),
            "distance_m": round(stats.distance_m, 3),
            "final_position_m": final[:3, 3].round(3).tolist(),
            "final_heading_deg": round(float(np.degrees(np.arctan2(final[1, 0], final[0, 0]))), 3),
            "odometry_jumps": self.odometry.jumps,
            "unlabeled_around_jumps": self.labeler.unlabeled_around_jumps,
            "latency_ms": percentiles(lat),
            "settle_ms": {**percentiles(settle), "max": round(float(settle.max()), 2)},
            "foreground_ms": stage_percentiles(stats.stage_ms),
            "wall_s": round(wall, 3),
            "stream_s": round(streamed, 3),
            "realtime_factor": round(sensor / streamed, 3) if streamed > 0 and sensor > 0 else None,
        }
        out |= {"init": self.init, "training_start": self.training_start}
        if self.trainer is not None:
            trainer, online = self.trainer, self.config.online
            out |= {
                "adapt": online.adapt,
                "trainer_steps": trainer.steps,
                "head_steps": trainer.head_steps,
                "encoder_steps": trainer.encoder_steps,
                "refreshed_features": trainer.refreshed,
                "nonfinite_steps": trainer.guard.skipped,
                "rejected_updates": trainer.holdout.rejected() if trainer.holdout else 0,
                "learning_stopped": trainer.stopped,
                "model_version": trainer.version,
                "replay_frames": stats.replay_frames,
                "checkpoint": str(trainer.checkpoint_path),
                "lockstep": online.lockstep,
                "lockstep_encoder": None if online.lockstep is None else online.lockstep_encoder,
            }
            for kind in ("head", "encoder"):
                sps = trainer.steps_per_second(kind)
                out[f"{kind}_steps_per_s"] = round(sps, 3) if sps else None
                per_frame = getattr(trainer, f"{kind}_steps") / max(1, stats.frames)
                out[f"{kind}_steps_per_frame"] = round(per_frame, 4)
            # the old single figure: the rate of whichever step dominates the schedule
            fast = "encoder" if online.adapt == "full" else "head"
            out["trainer_steps_per_s"] = out[f"{fast}_steps_per_s"]
            if trainer.holdout is not None:
                out["guard"] = trainer.holdout.summary()
        if self.prequential.segments:
            out["prequential"] = self.prequential.summary()
            if self.run_dir is not None:
                rejected = out.get("guard", {}).get("rejected_frames")
                self.prequential.plot(
                    self.run_dir / PLOT_NAME, training_start=self.training_start, rejected=rejected
                )
                out["prequential_plot"] = str(self.run_dir / PLOT_NAME)
        return out


def with_sessions(session: dict, earlier: dict | None) -> dict:
    """The run's summary after a session: at the top level the newest session that took in
    frames (a resume with nothing left to add does not hide the figures before it), under
    ``sessions`` every session's own summary, oldest first."""
    if earlier is None:
        return session
    before = earlier.get("sessions") or [earlier]
    top = session if session["frames"] or not earlier.get("frames") else earlier
    return {**{k: v for k, v in top.items() if k != "sessions"}, "sessions": [*before, session]}


def stage_percentiles(stage_ms: dict[str, list[float]], first: int = 0) -> dict[str, dict]:
    """p50 and p95 (ms) of each foreground stage over the frames from ``first`` on."""
    return {stage: percentiles(ms[first:]) for stage, ms in stage_ms.items() if len(ms) > first}


def index_runs(indices: list[int]) -> list[list[int]]:
    """Frame indices as [first, last] runs of consecutive ones: which frames went unscored,
    short enough for the summary of a long drive."""
    runs: list[list[int]] = []
    for index in indices:
        if runs and index == runs[-1][1] + 1:
            runs[-1][1] = index
        else:
            runs.append([index, index])
    return runs


def percentiles(ms) -> dict[str, float]:
    """p50 and p95 of a series of times (ms), rounded for the summary."""
    return {f"p{q}": round(float(np.percentile(ms, q)), 2) for q in (50, 95)}


def _frozen_board(config: Config, weights: dict) -> SnapshotBoard:
    """A board holding one model that never changes: the frozen, init-only predictor."""
    model = TravModel(config.model)
    model.load_state_dict(weights)
    model.to(resolve_device(config.online.device))
    board = SnapshotBoard()
    board.publish(model, SnapshotInfo())
    return board
