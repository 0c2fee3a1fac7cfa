"""``online-trav info``: what a source holds."""

from __future__ import annotations

import json
from typing import Annotated

import typer

from online_trav.cli.app import (
    ConfigOpt,
    SetOpt,
    SourceArg,
    StartOpt,
    StopOpt,
    StrideOpt,
    app,
    user_errors,
)
from online_trav.config import load_config
from online_trav.sources import open_source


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
