"""The figures of a session's ``summary.json``: how the stream kept up, what the trainer did,
and the prequential figures with their plot; and how a resumed run keeps every session's."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from online_trav.online.adaptation import KINDS
from online_trav.online.run_folder import PLOT_NAME
from online_trav.online.stats import SessionStats, index_runs, percentiles, stage_percentiles

if TYPE_CHECKING:
    from online_trav.eval.prequential import Prequential
    from online_trav.labeling.labeler import Labeler
    from online_trav.odometry import Odometry
    from online_trav.online.trainer import OnlineTrainer


def stream_figures(
    stats: SessionStats, odometry: Odometry, labeler: Labeler, wall_s: float
) -> dict:
    """Frames, labels, distance and pose, latencies, stage times and the real-time factor."""
    sensor = (stats.last_time - stats.first_time) if stats.frames > 1 else 0.0
    # first to last frame taken in: start-up and the end-of-stream flush are not part
    # of keeping up, and with them no paced stream could reach 1
    streamed = (stats.last_push - stats.first_push) if stats.frames > 1 else 0.0
    lat = np.array(stats.latencies_ms) if stats.latencies_ms else np.zeros(1)
    settle = np.array(stats.settle_ms) if stats.settle_ms else np.zeros(1)
    final = odometry.last_pose
    return {
        "frames": stats.frames,
        "posed": stats.posed,
        "labeled": stats.labeled,
        "provisional_labels": stats.provisional_labels,
        "skipped_predictions": stats.skipped_predictions,
        "skipped_prediction_frames": index_runs(stats.unscored),
        "distance_m": round(stats.distance_m, 3),
        "final_position_m": final[:3, 3].round(3).tolist(),
        "final_heading_deg": round(float(np.degrees(np.arctan2(final[1, 0], final[0, 0]))), 3),
        "odometry_jumps": odometry.jumps,
        "unlabeled_around_jumps": labeler.unlabeled_around_jumps,
        "latency_ms": percentiles(lat),
        "settle_ms": {**percentiles(settle), "max": round(float(settle.max()), 2)},
        "foreground_ms": stage_percentiles(stats.stage_ms),
        "wall_s": round(wall_s, 3),
        "stream_s": round(streamed, 3),
        "realtime_factor": round(sensor / streamed, 3) if streamed > 0 and sensor > 0 else None,
    }


def trainer_figures(trainer: OnlineTrainer, stats: SessionStats) -> dict:
    """Steps of each kind (counts, rates, per frame), the guards' counts and the checkpoint."""
    online = trainer.config.online
    out = {
        "adapt": online.adapt,
        "trainer_steps": trainer.steps,
        "head_steps": trainer.head_steps,
        "encoder_steps": trainer.encoder_steps,
        "refreshed_features": trainer.refreshed,
        "nonfinite_steps": trainer.step_guard.skipped,
        "rejected_updates": trainer.rejected,
        "learning_stopped": trainer.stopped,
        "model_version": trainer.version,
        "replay_frames": stats.replay_frames,
        "checkpoint": str(trainer.checkpoint_path),
        "lockstep": online.lockstep,
        "lockstep_encoder": None if online.lockstep is None else online.lockstep_encoder,
    }
    for kind in KINDS:
        sps = trainer.steps_per_second(kind)
        out[f"{kind}_steps_per_s"] = round(sps, 3) if sps else None
        per_frame = getattr(trainer, f"{kind}_steps") / max(1, stats.frames)
        out[f"{kind}_steps_per_frame"] = round(per_frame, 4)
    # the old single figure: the rate of whichever step dominates the schedule
    out["trainer_steps_per_s"] = out[f"{trainer.adapt.fast_kind}_steps_per_s"]
    if trainer.publish_guard is not None:
        out["guard"] = trainer.publish_guard.summary()
    return out


def prequential_figures(
    prequential: Prequential,
    run_dir: Path | None,
    training_start: int | None,
    rejected: list[int] | None,
) -> dict:
    """The prequential summary, and its plot in the run folder (rejected updates marked)."""
    out = {"prequential": prequential.summary()}
    if run_dir is not None:
        prequential.plot(run_dir / PLOT_NAME, training_start=training_start, rejected=rejected)
        out["prequential_plot"] = str(run_dir / PLOT_NAME)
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
