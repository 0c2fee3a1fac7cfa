"""The commands of offline work on recorded data: ``compare``, ``label``, ``train``,
``eval`` and ``report``."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from online_trav.cli.app import (
    ConfigOpt,
    OutOpt,
    SetOpt,
    SourceArg,
    StartOpt,
    StopOpt,
    StrideOpt,
    VizOpt,
    app,
    check_viz,
    progress,
    user_errors,
    write_summary,
)
from online_trav.config import load_config
from online_trav.ownership import (
    COMPARISON,
    EVALUATION,
    LABEL_SET,
    REPORT,
    TRAINING_RUN,
    Use,
    owned,
)
from online_trav.sources import open_source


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
    labels: Annotated[
        Path | None,
        typer.Option(
            help="the labels of the label-position prior: a label set, a stream run or a"
            " training run (default: the first --online/--offline whose labels are found)"
        ),
    ] = None,
    config: ConfigOpt = None,
    set_: SetOpt = None,
    start: StartOpt = 0,
    stop: StopOpt = None,
    stride: StrideOpt = 1,
    out: OutOpt = None,
) -> None:
    """Online runs and offline models on the same frames: per condition segment, each run's
    prequential tail and recovery, and every model's final weights beside the row, 2-D
    position and label-position priors (AUROC, within-row, position-free AUROC, MaxF, AP);
    a table and a plot."""
    from online_trav.experiments.compare import compare_runs, format_table, plot_comparison

    cfg = load_config(config, set_ or [])
    frames = None
    if score:
        src = open_source(source, cfg, start, stop, stride)
        frames = progress(src, len(src), "score")
    with owned(out, COMPARISON, Use.REPLACE, "--out", "compare"):
        result = compare_runs(list(online or []), list(offline or []), frames, cfg, labels)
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
    from online_trav.labelset import remove_label_set
    from online_trav.viz import open_viewer

    cfg = load_config(config, set_ or [])
    check_viz(viz)
    src = open_source(source, cfg, start, stop, stride)
    use = Use.REPLACE if overwrite else Use.NEW
    again = "give a new folder, or --overwrite to replace it"
    with owned(out, LABEL_SET, use, "--out", "label", again):
        remove_label_set(out)  # the set --overwrite replaces
        viewer = open_viewer(viz, cfg.viz)
        try:
            summary = label_source(src, cfg, out, viewer)
        except BaseException:
            remove_label_set(out)  # a set is written whole or not at all
            raise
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
    use = Use.CONTINUE if resume else Use.NEW
    again = "continue it with --resume, or give a new folder"
    with owned(out, TRAINING_RUN, use, "--out", "train", again):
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
    labels: Annotated[
        Path | None,
        typer.Option(
            help="the labels the model learned from, for the label-position prior: a label"
            " set, a stream run or a training run (default: the checkpoint's own run)"
        ),
    ] = None,
) -> None:
    """AUROC, within-row AUROC (pairs of pixels in one image row), position-free AUROC
    (pairs at one pixel location in two frames: any function of the position scores 0.5),
    MaxF, AP (and PRE/REC/FPR/FNR) of a checkpoint against ground truth, next to three
    position priors (row, 2-D, label position) and a reference checkpoint, overall and per
    condition."""
    from online_trav.eval.evaluate import evaluate_model
    from online_trav.experiments.compare import format_evaluation
    from online_trav.experiments.training_labels import label_masks_of, training_label_masks

    cfg = load_config(config, set_ or [])
    src = open_source(source, cfg, start, stop, stride)
    with owned(out, EVALUATION, Use.REPLACE, "--out", "eval"):
        masks = label_masks_of(labels) if labels is not None else training_label_masks(model)
        result = evaluate_model(
            model, progress(src, len(src), "eval"), cfg, reference=reference, label_masks=masks
        )
        typer.echo(format_evaluation(result))  # the figures at a glance, then all of them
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
    with owned(out, REPORT, Use.CONTINUE, "--out", "report"):  # one report trains a cell
        result = run_report(plan)
    typer.echo((out / "report.md").read_text())
    typer.echo(f"computed {len(result['computed'])} cells: {', '.join(result['computed']) or '-'}")
    typer.echo(f"wrote {out / 'report.md'}, {out / 'report.json'}, {len(result['grids'])} grids")
