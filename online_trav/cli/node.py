"""``online-trav ros2``: the live ROS 2 node over rmw_zenoh."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer

from online_trav.cli.app import (
    ConfigOpt,
    SetOpt,
    VizOpt,
    app,
    check_viz,
    user_errors,
    write_summary,
)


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

    check_viz(viz)
    summary = run_node(
        image, points, camera_info, config, list(set_ or []), init, out, resume, domain_id,
        connect, viz, learn,
    )
    write_summary(summary, None)  # the session wrote it to the run folder
