"""The layout every recording and live stream is sent with (a rerun blueprint).

Without one, rerun's automatic layout puts the camera image and its five overlays (label,
provisional label, score, traversable mask, ground truth) in six tabs of one panel, so the
score and the label are never side by side, and the running AUROC curves hide in tabs behind
the latency plot. What the mission is about is whether the score agrees with the labels it
learns from and with the truth, live, and where that lands on the ground; so the layout is:

- top row, three 2-D views of the camera space side by side: the image with the **score**
  over it, with the **label** over it, and with the **ground truth** over it. Each view holds
  the image and one overlay (``contents``); the score, a colour image, is drawn above the
  camera image at half opacity and the camera image opaque (overrides), the two masks carry
  their own alpha in their annotation colours and draw above images by default;
- bottom left, the **world** in 3-D: trajectory, LiDAR scan, scored points, grid, contacts,
  and the camera's frustum with its image (the overlays are left to the 2-D views);
- bottom right, the **running figures** in view: the prequential AUROC, within-row and
  position-free AUROC and the row prior in one plot (they are read against each other), and
  below it the trainer's and the model's steps and versions; latency, losses and the replay
  size in tabs behind them, as they matter less at a glance.

The camera's entity is ``world/lidar/camera`` when the source is calibrated and ``camera``
when it is not (``Viewer.image_path``); the viewer resends the layout for the latter when
the first uncalibrated image arrives.
"""

from __future__ import annotations

import rerun as rr
import rerun.blueprint as rrb

CALIBRATED_CAMERA = "world/lidar/camera"
UNCALIBRATED_CAMERA = "camera"
SCORE_OPACITY = 0.5
SCORE_DRAW_ORDER = -5.0  # above a colour image's default (-10), below the masks' (0)


def camera_view(camera: str, overlay: str, name: str, jpeg: bool) -> rrb.Spatial2DView:
    """A 2-D view of the camera space: the camera image and one overlay over it."""
    image = rr.EncodedImage if jpeg else rr.Image  # how Viewer.rgb stores colour images
    overrides = {}
    if overlay == "score":  # a colour image over a colour image: say which is on top
        overrides = {
            f"{camera}/image": image.from_fields(opacity=1.0),
            f"{camera}/score": image.from_fields(
                opacity=SCORE_OPACITY, draw_order=SCORE_DRAW_ORDER
            ),
        }
    return rrb.Spatial2DView(
        origin=camera,
        contents=[f"+ {camera}/image", f"+ {camera}/{overlay}"],
        name=name,
        overrides=overrides,
    )


def blueprint(camera: str = CALIBRATED_CAMERA, jpeg: bool = True) -> rrb.Blueprint:
    """The layout (module docstring). ``camera``: the entity of the camera (its image lives
    at ``camera/image``); ``jpeg``: whether colour images are stored JPEG-compressed."""
    views = [
        camera_view(camera, "score", "score over the image", jpeg),
        camera_view(camera, "label", "label over the image", jpeg),
        camera_view(camera, "ground_truth", "ground truth over the image", jpeg),
    ]
    world = rrb.Spatial3DView(
        origin="world",
        contents=[
            "+ world/**",
            f"- {CALIBRATED_CAMERA}/**",
            f"+ {CALIBRATED_CAMERA}",  # the frustum (more specific rules win)
            f"+ {CALIBRATED_CAMERA}/image",
        ],
        name="world: trajectory, points, grid",
    )
    running = rrb.TimeSeriesView(
        origin="metrics/prequential", name="running prequential AUROC (row prior beside)"
    )
    steps = rrb.TimeSeriesView(
        contents=["+ metrics/trainer/**", "+ metrics/model/**"],
        name="trainer and model steps, guard rejections",
    )
    behind = [
        rrb.TimeSeriesView(origin="metrics/latency_ms", name="latency (ms)"),
        rrb.TimeSeriesView(origin="metrics/loss", name="losses"),
        rrb.TimeSeriesView(origin="metrics/replay_frames", name="replay frames"),
    ]
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(*views),
            rrb.Horizontal(
                world,
                rrb.Vertical(running, rrb.Tabs(steps, *behind), row_shares=[3, 2]),
                column_shares=[1, 1],
            ),
            row_shares=[2, 3],
        ),
        rrb.BlueprintPanel(state="collapsed"),
        rrb.SelectionPanel(state="collapsed"),
        rrb.TimePanel(timeline="frame", state="collapsed"),  # the play bar and the slider
    )
