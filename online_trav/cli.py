"""The ``online-trav`` command.

Every command takes ``--config FILE`` and ``--set dotted.key=value``; commands that read a
source take ``--start/--stop/--stride``; commands that produce figures print them and write
``summary.json`` to ``--out``. User errors end with one ``error:`` line and exit code 2.
"""

from __future__ import annotations

import contextlib
import functools
import json
import logging
import signal
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated, Any

import typer
from tqdm import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from online_trav.config import Config, ConfigError, for_labeler, load_config
from online_trav.online.worker import prefetched
from online_trav.runlock import run_lock
from online_trav.sources import DEFAULT_SOURCE, FrameError, SourceError, open_source
from online_trav.sources.base import Source

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Online self-supervised traversability learning for off-road vehicles.",
)

SOURCE_HELP = (
    "kitti:DIR | folder:DIR | rellis:DIR | rosbag:BAG?image=T&points=T[&info=T] | "
    "synthetic:PRESET[,PRESET...]\\[@N]\\[?seed=S]"
)
SourceArg = Annotated[str, typer.Argument(help=SOURCE_HELP)]
ConfigOpt = Annotated[Path | None, typer.Option("--config", "-c", help="YAML preset")]
SetOpt = Annotated[
    list[str] | None,
    typer.Option("--set", "-s", help="override a config key: dotted.key=value (repeatable)"),
]
StartOpt = Annotated[int, typer.Option(help="first frame index")]
StopOpt = Annotated[int | None, typer.Option(help="frame index to stop before")]
StrideOpt = Annotated[int, typer.Option(help="read every N-th frame")]
OutOpt = Annotated[Path | None, typer.Option("--out", "-o", help="folder for summary.json")]
VizOpt = Annotated[str, typer.Option(help="save:PATH.rrd | serve[:PORT] | serve:HOST:PORT | none")]

log = logging.getLogger("online_trav")

# OSError: a run folder on a read-only or full disk, or under a file
USER_ERRORS = (ConfigError, SourceError, FrameError, ValueError, OSError)


def user_errors(command: Callable) -> Callable:
    """Report user errors as one line and exit 2, instead of a traceback."""

    @functools.wraps(command)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        logging.basicConfig(format="%(levelname)s: %(message)s", level=logging.WARNING)
        try:
            with logging_redirect_tqdm():
                return command(*args, **kwargs)
        except USER_ERRORS as exc:
            _finish_progress_bars()
            typer.echo(f"error: {error_line(exc)}", err=True)
            raise typer.Exit(2) from None

    return wrapper


def error_line(exc: Exception) -> str:
    """The error's message; an OSError's as ``PATH: what`` rather than ``[Errno N] ...``."""
    if isinstance(exc, OSError) and exc.strerror and exc.filename:
        return f"{exc.filename}: {exc.strerror}"
    return str(exc)


def _finish_progress_bars() -> None:
    """Close the progress bars a failing command left open, so that its error line starts
    a line of its own instead of continuing the bar's."""
    for bar in list(getattr(tqdm, "_instances", ())):
        bar.close()


def progress(items: Any, total: int, desc: str) -> Iterator[Any]:
    """``items`` behind a progress bar that appears with the first item, so that an error
    before it (a bad checkpoint, found while the models load) is the only line."""
    yield from tqdm(items, total=total, desc=desc, unit="frame")


def write_summary(summary: dict, out: Path | None) -> None:
    """Print a summary and, with --out, write it as summary.json."""
    text = json.dumps(summary, indent=2)
    typer.echo(text)
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "summary.json").write_text(text + "\n")


@app.command()
@user_errors
def info(
    source: SourceArg,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    start: StartOpt = 0,
    stop: StopOpt = None,
    stride: StrideOpt = 1,
    as_json: Annotated[bool, typer.Option("--json", help="print JSON only")] = False,
) -> None:
    """Frames, rate, sensors and calibration of a source."""
    cfg = load_config(config, set_ or [])
    details = open_source(source, cfg, start, stop, stride).info()
    if as_json:
        typer.echo(json.dumps(details, indent=2))
        return
    width_height = details["image_size"]
    typer.echo(f"source       {details['source']}")
    typer.echo(f"frames       {details['frames']} of {details['total_frames']}")
    typer.echo(f"rate         {details['rate_hz']:.2f} Hz")
    typer.echo(f"image        {'x'.join(map(str, width_height)) if width_height else 'unknown'}")
    typer.echo(f"lidar        {'yes' if details['has_lidar'] else 'no'}")
    typer.echo(f"labels       {details['labeler']}")
    typer.echo(f"poses        {'yes' if details['has_poses'] else 'no'}")
    typer.echo(f"ground truth {'yes' if details['has_ground_truth'] else 'no'}")
    calib = details["calibration"]
    if calib:
        typer.echo(
            f"camera       fx {calib['fx']:.1f} fy {calib['fy']:.1f} "
            f"cx {calib['cx']:.1f} cy {calib['cy']:.1f}"
        )
        typer.echo(
            "T_cam_lidar  "
            + "\n             ".join(
                " ".join(f"{v:9.5f}" for v in row) for row in calib["T_cam_lidar"]
            )
        )


@app.command()
@user_errors
def stream(
    source: SourceArg = DEFAULT_SOURCE,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    start: StartOpt = 0,
    stop: StopOpt = None,
    stride: StrideOpt = 1,
    out: Annotated[
        Path | None,
        typer.Option(
            "--out",
            "-o",
            help="run folder: replay memory, checkpoints, summary.json, plot "
            "(default runs/stream-DATE-TIME)",
        ),
    ] = None,
    viz: VizOpt = "none",
    learn: Annotated[
        bool,
        typer.Option(
            "--learn/--no-learn", help="online learning (off: odometry, labels and viewer only)"
        ),
    ] = True,
    lockstep: Annotated[
        float | None,
        typer.Option(
            help="reproducible mode: N head steps per frame in the foreground (adapt full:"
            " whole-network steps); fractions accumulate"
        ),
    ] = None,
    encoder_steps: Annotated[
        float | None,
        typer.Option(
            help="with --lockstep, two_speed: encoder steps per frame (online.lockstep_encoder)"
        ),
    ] = None,
    adapt: Annotated[
        str | None,
        typer.Option(help="two_speed | heads | full (online.adapt)"),
    ] = None,
    init: Annotated[
        Path | None,
        typer.Option(
            help="start from this checkpoint (of `train` or an earlier stream); with"
            " --no-learn it scores frozen"
        ),
    ] = None,
    realtime: Annotated[
        bool,
        typer.Option("--realtime", help="pace to the sensor clock; stale frames are not scored"),
    ] = False,
    resume: Annotated[
        Path | None,
        typer.Option(help="continue a run: reopen its replay memory and newest checkpoint"),
    ] = None,
) -> None:
    """Stream a source (default: the synthetic world), predicting and learning as it drives."""
    from online_trav.online.session import REPLAY_NAME

    if resume is not None and out is not None and resume != out:
        raise ValueError("--resume RUN writes into RUN; leave out --out or give the same folder")
    if resume is not None and not resume.is_dir():
        raise FileNotFoundError(f"--resume {resume}: run folder does not exist")
    overrides = list(set_ or [])
    for key, value in (
        ("lockstep", lockstep), ("lockstep_encoder", encoder_steps), ("adapt", adapt)
    ):
        if value is not None:
            overrides.append(f"online.{key}={value}")
    cfg = load_config(config, overrides)
    run_dir = resume or out
    if run_dir is None and learn:
        run_dir = Path("runs") / time.strftime("stream-%Y%m%d-%H%M%S")
    with run_lock(run_dir):  # before looking inside: a second stream must not get this far
        if resume is None and run_dir is not None and (run_dir / REPLAY_NAME).exists():
            raise ValueError(
                f"--out {run_dir} already holds a run ({REPLAY_NAME}): continue it with"
                f" --resume {run_dir}, or give a new folder"
            )
        src = open_source(source, cfg, start, stop, stride)
        summary = _stream_source(
            src, cfg, run_dir, viz, learn=learn, resume=resume is not None, init=init,
            realtime=realtime,
        )
    write_summary(summary, None)  # the session wrote it to the run folder


class FrameInterrupts:
    """SIGINT and SIGTERM end a stream between two frames: a signal that arrives while a
    frame is pushed (or the session starts) waits for that to finish; a second one does
    not wait. Raised inside a push, it left one SIGINT'd run with 103 frames counted and
    104 scored; raised while the session started, it skipped the session's close."""

    def __init__(self) -> None:
        self.holding = False
        self.pending: str | None = None

    def __call__(self, signum: int, frame: Any) -> None:
        name = signal.Signals(signum).name
        if self.holding and self.pending is None:
            self.pending = name
            return
        raise KeyboardInterrupt(name)

    @contextlib.contextmanager
    def held(self) -> Iterator[None]:
        """A signal in this block is kept for ``raise_pending``."""
        self.holding = True
        try:
            yield
        finally:
            self.holding = False

    def raise_pending(self) -> None:
        if self.pending is not None:
            raise KeyboardInterrupt(self.pending)

    @contextlib.contextmanager
    def installed(self) -> Iterator[FrameInterrupts]:
        """Handle both signals in this block; the earlier handlers come back after it."""
        earlier = {s: signal.signal(s, self) for s in (signal.SIGINT, signal.SIGTERM)}
        try:
            yield self
        finally:
            for signum, handler in earlier.items():
                signal.signal(signum, handler)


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
                realtime=realtime,
            )
        pacer = RealtimePacer(cfg.online.realtime_stale_s) if realtime else None
        interrupted = None
        # --resume: frames of this source the replay memory holds with their final labels
        # (those after, provisional ones included, are streamed again to get theirs)
        stored_up_to = None
        already_stored = 0
        stopped = None  # why online learning stopped, once it has
        try:
            interrupts.raise_pending()
            online = session.config.online
            frames = prefetched(src, online.read_ahead, online.background_nice)
            bar = tqdm(frames, total=len(src), desc="stream", unit="frame")
            for frame in bar:
                if resume and session.replay is not None:
                    if stored_up_to is None:
                        stored_up_to = session.replay.last_frame_index(
                            frame.sequence, final_only=True
                        )
                        stored_up_to = -1 if stored_up_to is None else stored_up_to
                        if stored_up_to >= 0:
                            log.warning(
                                "--resume: frames up to %d have their final labels; going on"
                                " after it",
                                stored_up_to,
                            )
                    if frame.index <= stored_up_to:
                        already_stored += 1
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
                        "source": src.spec,
                        "labeler": src.labeler,
                        "skipped": src.skipped.count + session.stats.skipped_predictions,
                        "skipped_bad_frames": src.skipped.count,
                        "skipped_frames": {str(k): v for k, v in src.skipped.reasons.items()},
                        "interrupted": interrupted,
                        "already_stored": already_stored,
                    }
                )
    return summary


@app.command()
@user_errors
def compare(
    source: SourceArg,
    online: Annotated[
        list[Path] | None,
        typer.Option(help="run folder of `online-trav stream` (repeatable)"),
    ] = None,
    offline: Annotated[
        list[Path] | None,
        typer.Option(help="checkpoint of `online-trav train` (repeatable)"),
    ] = None,
    score: Annotated[
        bool,
        typer.Option(
            "--score/--no-score",
            help="score every model's final weights on the frames (off: prequential only)",
        ),
    ] = True,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    start: StartOpt = 0,
    stop: StopOpt = None,
    stride: StrideOpt = 1,
    out: OutOpt = None,
) -> None:
    """Online runs and offline models on the same frames: per condition segment, each run's
    prequential tail and recovery, and every model's final weights; a table and a plot."""
    from online_trav.experiments.compare import compare_runs, format_table, plot_comparison

    cfg = load_config(config, set_ or [])
    frames = None
    if score:
        src = open_source(source, cfg, start, stop, stride)
        frames = progress(src, len(src), "score")
    result = compare_runs(list(online or []), list(offline or []), frames, cfg)
    result["source"] = source
    typer.echo(format_table(result))
    if out is not None:
        plot_comparison(result, out / "compare.png")
        result["plot"] = str(out / "compare.png")
    write_summary(result, out)


@app.command()
@user_errors
def label(
    source: SourceArg,
    out: Annotated[Path, typer.Option("--out", "-o", help="label set folder to write")],
    config: ConfigOpt = None,
    set_: SetOpt = None,
    start: StartOpt = 0,
    stop: StopOpt = None,
    stride: StrideOpt = 1,
    viz: VizOpt = "none",
    overwrite: Annotated[
        bool, typer.Option("--overwrite", help="replace the label set already in --out")
    ] = False,
) -> None:
    """Self-supervised labels from the vehicle's own trajectory: images, PU masks, poses and
    summary.json (precision and recall against ground truth where the source has it)."""
    from online_trav.labeling.run import label_source
    from online_trav.labelset import claim_folder
    from online_trav.viz import open_viewer

    cfg = load_config(config, set_ or [])
    src = open_source(source, cfg, start, stop, stride)
    with run_lock(out):
        claim_folder(out, overwrite)
        viewer = open_viewer(viz, cfg.viz)
        try:
            summary = label_source(src, cfg, out, viewer)
        finally:
            viewer.close()
    summary.pop("empty_frames")
    write_summary(summary, None)  # label_source wrote summary.json into the label set


@app.command()
@user_errors
def train(
    labels: Annotated[Path, typer.Option(help="label set folder (images/, labels/, ...)")],
    out: Annotated[Path, typer.Option("--out", "-o", help="run folder for the checkpoint")],
    config: ConfigOpt = None,
    set_: SetOpt = None,
    resume: Annotated[bool, typer.Option(help="continue from RUN/checkpoint.pt")] = False,
    init: Annotated[
        Path | None,
        typer.Option(help="fine-tune from this checkpoint's weights (fresh optimiser, schedule)"),
    ] = None,
    supervised: Annotated[
        bool,
        typer.Option(help="train on the ground-truth masks (gt/): the supervised upper bound"),
    ] = False,
) -> None:
    """Train offline on a finished label set (torchrun: python -m online_trav.learning.offline)."""
    from online_trav.learning.offline import train_offline

    cfg = load_config(config, set_ or [])
    with run_lock(out):
        write_summary(train_offline(labels, cfg, out, resume, init, supervised), out)


@app.command("eval")
@user_errors
def evaluate(
    source: SourceArg,
    model: Annotated[Path, typer.Option("--model", "-m", help="checkpoint to evaluate")],
    config: ConfigOpt = None,
    set_: SetOpt = None,
    start: StartOpt = 0,
    stop: StopOpt = None,
    stride: StrideOpt = 1,
    out: OutOpt = None,
    reference: Annotated[
        Path | None,
        typer.Option(help="a second checkpoint (e.g. the supervised bound) scored beside it"),
    ] = None,
) -> None:
    """AUROC, within-row AUROC (pairs of pixels in one image row: any function of the row
    scores 0.5), MaxF, AP (and PRE/REC/FPR/FNR) of a checkpoint against ground truth, next to
    the row prior (and a reference checkpoint), overall and per condition."""
    from online_trav.eval.evaluate import evaluate_model

    cfg = load_config(config, set_ or [])
    src = open_source(source, cfg, start, stop, stride)
    result = evaluate_model(model, progress(src, len(src), "eval"), cfg, reference=reference)
    write_summary({"source": src.spec, **result}, out)


@app.command()
@user_errors
def report(
    spec: Annotated[
        str, typer.Argument(help="synthetic training spec, e.g. synthetic:paved,unpaved@300")
    ],
    out: Annotated[Path, typer.Option("--out", "-o", help="report folder (cells cached here)")],
    config: ConfigOpt = None,
    set_: SetOpt = None,
    minutes: Annotated[
        float | None, typer.Option(help="training budget per cell (train.max_minutes)")
    ] = None,
    rows: Annotated[
        str | None, typer.Option(help="comma-separated rows (default all; ours always)")
    ] = None,
    eval_frames: Annotated[int, typer.Option(help="held-out frames per condition")] = 101,
    eval_stride: Annotated[int, typer.Option(help="every Nth held-out frame")] = 2,
    also: Annotated[
        list[str] | None, typer.Option(help="a real source with ground truth to score on too")
    ] = None,
) -> None:
    """The paper's tables: methods x conditions and the ablation rows, trained and
    evaluated on the synthetic world; resumes from the cells already in --out."""
    from online_trav.experiments.report import run_report
    from online_trav.experiments.report_plan import ReportPlan, select_rows

    if not spec.startswith("synthetic:"):
        raise ValueError(f"report: {spec!r} is not a synthetic: spec")
    base = [*(set_ or []), *([f"train.max_minutes={minutes}"] if minutes is not None else [])]
    plan = ReportPlan(
        spec=spec,
        out=out,
        config=load_config(config, base),
        configure=lambda extra: load_config(config, [*base, *extra]),
        rows=select_rows(rows),
        eval_frames=eval_frames,
        eval_stride=eval_stride,
        also=tuple(also or ()),
    )
    with run_lock(out):  # two reports in one folder would train and write the same cells
        result = run_report(plan)
    typer.echo((out / "report.md").read_text())
    typer.echo(f"computed {len(result['computed'])} cells: {', '.join(result['computed']) or '-'}")
    typer.echo(f"wrote {out / 'report.md'}, {out / 'report.json'}, {len(result['grids'])} grids")


@app.command()
@user_errors
def ros2(
    image: Annotated[
        str, typer.Option(help="camera topic: sensor_msgs/Image or CompressedImage")
    ],
    points: Annotated[str, typer.Option(help="LiDAR topic: sensor_msgs/PointCloud2")],
    camera_info: Annotated[
        str | None,
        typer.Option(help="sensor_msgs/CameraInfo topic (else sources.rosbag.K)"),
    ] = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    init: Annotated[
        Path | None, typer.Option(help="start from this checkpoint (of `train` or a stream)")
    ] = None,
    out: Annotated[
        Path | None,
        typer.Option("--out", "-o", help="run folder (default runs/ros2-DATE-TIME)"),
    ] = None,
    resume: Annotated[
        Path | None,
        typer.Option(help="continue a run: reopen its replay memory and newest checkpoint"),
    ] = None,
    domain_id: Annotated[
        int | None, typer.Option(help="ROS domain id (default ros2.domain_id, $ROS_DOMAIN_ID, 0)")
    ] = None,
    connect: Annotated[
        list[str] | None,
        typer.Option(help="Zenoh endpoint of the rmw_zenoh router (repeatable; ros2.connect)"),
    ] = None,
    viz: VizOpt = "none",
    learn: Annotated[
        bool, typer.Option("--learn/--no-learn", help="online learning (off: --init scores)")
    ] = True,
) -> None:
    """A live ROS 2 node over rmw_zenoh (pip install -e '.\\[ros2]'): camera and LiDAR in, the
    traversability score, its mask and a status out, learning as the vehicle drives."""
    from online_trav.ros2.command import run_node

    summary = run_node(
        image, points, camera_info, config, list(set_ or []), init, out, resume, domain_id,
        connect, viz, learn,
    )
    write_summary(summary, None)  # the session wrote it to the run folder


def main() -> None:
    app()


if __name__ == "__main__":
    main()
