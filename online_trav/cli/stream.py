"""``online-trav stream``: a source through the live session, predicting and learning as it
drives, until the source ends or a signal stops it between two frames."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from tqdm import tqdm

from online_trav.cli.app import (
    ConfigOpt,
    SetOpt,
    SourceArg,
    StartOpt,
    StopOpt,
    StrideOpt,
    VizOpt,
    app,
    check_viz,
    log,
    progress,
    user_errors,
    write_summary,
)
from online_trav.cli.interrupts import FrameInterrupts
from online_trav.config import Config, for_labeler, load_config
from online_trav.frames import Frame
from online_trav.labelset import LabelSet
from online_trav.online.run_folder import live_run_folder, owned_run
from online_trav.online.worker import prefetched
from online_trav.sources import DEFAULT_SOURCE, open_source
from online_trav.sources.base import Source

if TYPE_CHECKING:
    from replay import ReplayMemory

RunOpt = Annotated[
    Path | None,
    typer.Option(
        "--out",
        "-o",
        help="run folder: replay memory, checkpoints, summary.json, plot "
        "(default runs/stream-DATE-TIME)",
    ),
]
LearnOpt = Annotated[
    bool,
    typer.Option(
        "--learn/--no-learn", help="online learning (off: odometry, labels and viewer only)"
    ),
]
LockstepOpt = Annotated[
    float | None,
    typer.Option(
        help="reproducible mode: N head steps per frame in the foreground (adapt full:"
        " whole-network steps); fractions accumulate"
    ),
]
EncoderStepsOpt = Annotated[
    float | None,
    typer.Option(
        help="with --lockstep, two_speed: encoder steps per frame (online.lockstep_encoder)"
    ),
]
AdaptOpt = Annotated[str | None, typer.Option(help="two_speed | heads | full (online.adapt)")]
InitOpt = Annotated[
    Path | None,
    typer.Option(
        help="start from this checkpoint (of `train` or an earlier stream); with"
        " --no-learn it scores frozen"
    ),
]
RealtimeOpt = Annotated[
    bool, typer.Option("--realtime", help="pace to the sensor clock; stale frames are not scored")
]
HeldoutOpt = Annotated[
    str | None,
    typer.Option(
        help="source whose frames score the final model after the stream (default: a"
        " synthetic source's next seed; 'none': skip; evaluation.heldout_frames of them)"
    ),
]
ResumeOpt = Annotated[
    Path | None,
    typer.Option(help="continue a run: reopen its replay memory and newest checkpoint"),
]


@app.command()
@user_errors
def stream(
    source: SourceArg = DEFAULT_SOURCE,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    start: StartOpt = 0,
    stop: StopOpt = None,
    stride: StrideOpt = 1,
    out: RunOpt = None,
    viz: VizOpt = "none",
    learn: LearnOpt = True,
    lockstep: LockstepOpt = None,
    encoder_steps: EncoderStepsOpt = None,
    adapt: AdaptOpt = None,
    init: InitOpt = None,
    realtime: RealtimeOpt = False,
    resume: ResumeOpt = None,
    heldout: HeldoutOpt = None,
) -> None:
    """Stream a source (default: the synthetic world), predicting and learning as it drives;
    then score its final model on held-out frames beside the three position priors."""
    run_dir = live_run_folder(out, resume, learn, "stream")
    overrides = list(set_ or [])
    for key, value in (
        ("lockstep", lockstep), ("lockstep_encoder", encoder_steps), ("adapt", adapt)
    ):
        if value is not None:
            overrides.append(f"online.{key}={value}")
    cfg = load_config(config, overrides)
    check_viz(viz)
    src = open_source(source, cfg, start, stop, stride)  # a bad one makes no folder
    heldout_source = _heldout_source(src, cfg, heldout, run_dir)
    if cfg.online.rehearse_labels and learn and resume is None:  # nor does a bad label set
        LabelSet(cfg.online.rehearse_labels)
    with owned_run(run_dir, resume is not None, "stream"):
        summary = _stream_source(
            src, cfg, run_dir, viz, learn=learn, resume=resume is not None, init=init,
            realtime=realtime,
        )
        if heldout_source is not None and not summary.get("interrupted"):
            summary = _with_heldout(summary, src, cfg, run_dir, heldout_source)
    write_summary(summary, None)  # the session wrote it to the run folder


def _heldout_source(src: Source, cfg: Config, named: str | None, run_dir) -> str | None:
    """The spec of the frames that score the final model, opened once now so that a bad
    one fails before the stream rather than after it; None where there are none."""
    from online_trav.experiments.heldout import heldout_spec

    spec = heldout_spec(src.spec, named)
    if spec is None or run_dir is None or not cfg.evaluation.heldout_frames:
        if named is None and spec is None:
            log.info("no held-out frames for %s: name a source with --heldout", src.spec)
        return None
    open_source(spec, cfg)
    return spec


def _with_heldout(summary: dict, src: Source, cfg: Config, run_dir: Path, spec: str) -> dict:
    """The summary with ``heldout``, the final model's figures on the held-out frames
    (written to the run's summary.json too); unchanged where no model was saved."""
    from online_trav.experiments.heldout import score_heldout
    from online_trav.files import write_json
    from online_trav.online.run_folder import CHECKPOINT_NAME, SUMMARY_NAME

    checkpoint = run_dir / CHECKPOINT_NAME
    if not checkpoint.is_file():
        return summary
    span = src.indices().stop
    summary = {**summary, "heldout": score_heldout(checkpoint, run_dir, spec, cfg, span, progress)}
    write_json(run_dir / SUMMARY_NAME, summary)
    return summary


def _stream_source(
    src: Source,
    cfg: Config,
    run_dir: Path | None,
    viz: str,
    learn: bool,
    resume: bool,
    init: Path | None,
    realtime: bool,
) -> dict:
    """The stream loop over an open source; returns the session's summary."""
    from online_trav.online.pacing import RealtimePacer
    from online_trav.online.session import Session
    from online_trav.viz import open_viewer

    cfg = for_labeler(cfg, src.labeler)
    # before the viewer starts: a SIGTERM during start-up must still close its server
    with FrameInterrupts().installed() as interrupts:
        with interrupts.held():
            session = Session(
                cfg, run_dir, open_viewer(viz, cfg.viz), learn=learn, resume=resume, init=init,
                realtime=realtime, ground_truth=src.ground_truth_on_ground(),
            )
        pacer = RealtimePacer(cfg.online.realtime_stale_s) if realtime else None
        interrupted = None
        stored = StoredFrames(session.replay if resume else None)
        stopped = None  # why online learning stopped, once it has
        try:
            interrupts.raise_pending()
            online = session.config.online
            frames = prefetched(src, online.read_ahead, online.background_nice)
            bar = tqdm(frames, total=len(src), desc="stream", unit="frame")
            for frame in bar:
                if stored.skip(frame):
                    continue
                with interrupts.held():
                    if session.stats.first_push is None:  # before the clock starts: the trace
                        session.warm_up(frame)
                    predict = pacer.wait(frame.time) if pacer else True
                    prediction = session.push(frame, predict=predict)
                interrupts.raise_pending()
                bar.set_postfix(session.progress(prediction), refresh=False)
                if stopped is None and session.trainer is not None and session.trainer.stopped:
                    stopped = session.trainer.stopped  # said once; scoring goes on
                    tqdm.write(f"error: {stopped}", file=sys.stderr)
        except KeyboardInterrupt as exc:
            interrupted = str(exc) or "SIGINT"
        finally:
            with interrupts.held():  # a signal now would cut the close short
                summary = session.close(
                    extra={
                        **_source_figures(src, session.stats.skipped_predictions),
                        "interrupted": interrupted,
                        "already_stored": stored.count,
                    }
                )
    return summary


def _source_figures(src: Source, unscored: int) -> dict:
    """What the summary says of the source: its spec and labeler, and the frames skipped
    (bad ones, and with ``unscored`` those stale in real time)."""
    return {
        "source": src.spec,
        "labeler": src.labeler,
        "skipped": src.skipped.count + unscored,
        "skipped_bad_frames": src.skipped.count,
        "skipped_frames": {str(k): v for k, v in src.skipped.reasons.items()},
    }


class StoredFrames:
    """With --resume, the frames of this source that the replay memory holds with their
    final labels: they are passed over, and those after (provisional ones included) are
    streamed again to get theirs."""

    def __init__(self, replay: ReplayMemory | None) -> None:
        self.replay = replay
        self.up_to: int | None = None
        self.count = 0  # frames passed over

    def skip(self, frame: Frame) -> bool:
        """Whether ``frame`` is already stored (the first frame finds the last one)."""
        if self.replay is None:
            return False
        if self.up_to is None:
            last = self.replay.last_frame_index(frame.sequence, final_only=True)
            self.up_to = -1 if last is None else last
            if self.up_to >= 0:
                log.warning(
                    "--resume: frames up to %d have their final labels; going on after it",
                    self.up_to,
                )
        if frame.index > self.up_to:
            return False
        self.count += 1
        return True
