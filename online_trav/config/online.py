"""Online learning of `online-trav stream`: the replay memory, the trainer and predictor."""

from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, PositiveInt

from online_trav.config.base import Section

PredictorRuntime = Literal["onnxruntime", "torch"]
"""What runs the predictor's local branch on a CPU (``online.predictor_runtime``)."""


class ReplayConfig(Section):
    """The replay memory of online learning (a SQLite file in the run folder)."""

    capacity_frames: int = Field(600, gt=0, description="frames kept at most")
    capacity_mb: float = Field(512.0, gt=0, description="PNG bytes kept at most (MiB)")
    policy: Literal["fifo", "reservoir"] = Field(
        "reservoir", description="insertion: fifo keeps the newest, reservoir a uniform sample"
    )
    recent_ratio: float = Field(
        0.5, ge=0, le=1, description="share of each batch drawn from the newest frames"
    )
    recent_window: int = Field(40, gt=0, description="how many newest frames count as recent")
    seed: int = Field(0, description="seed of insertion and sampling draws")


class OnlineConfig(Section):
    """Background trainer and predictor of `online-trav stream`."""

    adapt: Literal["two_speed", "heads", "full"] = Field(
        "two_speed",
        description="what online learning updates: two_speed (heads on cached features"
        " often, the whole network on images seldom), heads (encoder frozen), full (every"
        " step the whole network)",
    )
    min_frames: int = Field(8, gt=0, description="replay frames before training starts")
    batch_size: int = Field(
        4, gt=0, description="images per encoder (whole-network) step (two views each)"
    )
    lr: float = Field(1e-3, gt=0, description="Adam learning rate (paper: 1e-3)")
    head_batch_size: int = Field(8, gt=0, description="cached frames per head step")
    head_lr: float = Field(
        1e-3, gt=0, description="Adam learning rate of the heads in two_speed and heads (full: lr)"
    )
    local_lr: float = Field(
        3e-3,
        gt=0,
        description="Adam learning rate of the local appearance branch online (its few"
        " hundred head steps in a 300-frame run)",
    )
    rehearse_labels: str | None = Field(
        None,
        description="a label set (`online-trav label` or `train`'s) stored in the replay memory"
        " before the stream's frames, so that a warm start keeps training on what it was"
        " trained on (online/rehearsal.py); null: none",
    )
    warm_start_lr_scale: float = Field(
        0.1,
        gt=0,
        le=1,
        description="--init multiplies lr, head_lr and local_lr by this: a trained network is"
        " fine-tuned, not relearned",
    )
    head_cluster_into_flow: Literal["auto", "always", "never"] = Field(
        "auto",
        description="head steps: let L_CE's gradient reach the flow (always, as in"
        " whole-network steps) or train only the prototypes with it (never); auto: always"
        " from scratch, never with --init",
    )
    head_logdet_cap: float | None = Field(
        1.0,
        gt=0,
        description="head steps reward the per-dimension log|det J| of positive cells only"
        " up to this (None: no bound)",
    )
    freeze_batchnorm: bool = Field(
        True,
        description="two_speed: encoder steps normalise with the BatchNorm running"
        " statistics and leave them as they are (full keeps training them; the local"
        " appearance branch's learn, see freeze_warm_branch_norms)",
    )
    freeze_warm_branch_norms: bool = Field(
        False,
        description="after a warm start the local appearance branch normalises with the"
        " BatchNorm statistics it came with and leaves them as they are (from scratch they"
        " start empty and always learn); docs/settings.md has what it costs and gains",
    )
    encoder_share: float = Field(
        0.25,
        ge=0,
        le=1,
        description="two_speed, background trainer: share of its time spent on encoder steps",
    )
    encoder_first_steps: int = Field(
        50,
        ge=0,
        description="two_speed from scratch, background trainer: encoder steps only until"
        " the encoder has had this many (a warm start goes straight to encoder_share)",
    )
    lockstep_encoder: float = Field(
        0.05,
        ge=0,
        description="two_speed with --lockstep: encoder steps per frame (fractions"
        " accumulate)",
    )
    feature_max_age: int = Field(
        10,
        ge=0,
        description="cached features more than this many encoder steps behind the scoring"
        " model are not trained on until refreshed",
    )
    refresh_per_encoder_step: int = Field(
        2, ge=0, description="stale or missing cached features re-encoded after each encoder step"
    )
    average_decay: float = Field(
        0.95,
        ge=0,
        lt=1,
        description="the predictor scores with this moving average of the weights (0: off)",
    )
    snapshot_every_steps: int = Field(
        5, gt=0, description="publish weights every N head steps (full: encoder steps)"
    )
    snapshot_every_s: float = Field(5.0, gt=0, description="or at least every T seconds")
    checkpoint_every_s: float = Field(
        10.0,
        gt=0,
        description="seconds between checkpoints: a kill loses the steps since the last one",
    )
    max_nonfinite_steps: int = Field(
        5,
        ge=1,
        description="training steps in a row skipped for a non-finite loss, gradient or"
        " weight before online learning stops (the stream goes on with the last good weights)",
    )
    max_update_ratio: float = Field(
        100.0,
        gt=0,
        description="a step that moves a weight tensor by more than this many times its norm"
        " (plus 1) diverged: it is skipped like a non-finite one",
    )
    guard_frames: int = Field(
        8,
        ge=0,
        description="the publishing guard: the newest N labeled frames are held out of"
        " training, and an update is published only if it scores them no worse than the"
        " weights that score now (PU AUROC of labeled against unlabeled cells); 0 publishes"
        " every update. From scratch only where the published score reads the cells"
        " (model.local_share below 1)",
    )
    guard_anchor: bool = Field(
        True,
        description="after a warm start (--init), a candidate must also score the held-out"
        " frames no worse than the warm start's weights",
    )
    guard_tolerance: float = Field(
        0.01,
        ge=0,
        description="the guard rejects a candidate whose PU figure on the held-out frames is"
        " more than this below the published weights'",
    )
    lockstep: float | None = Field(
        None,
        ge=0,
        description="reproducible mode: steps per frame taken in the foreground, head steps"
        " (two_speed, heads) or whole-network steps (full); fractions accumulate",
    )
    trainer_threads: int = Field(1, gt=0, description="torch threads of the trainer")
    trainer_nice: Annotated[int, Field(ge=0, le=19)] | Literal["auto"] = Field(
        "auto",
        description="Linux: the trainer thread runs this much nicer (0 to 19) than the rest,"
        " so it takes only the time the predictor and the bookkeeping leave; auto: 19 with"
        " --realtime, else 0",
    )
    background_nice: Annotated[int, Field(ge=0, le=19)] | Literal["auto"] = Field(
        "auto",
        description="Linux: the odometry process and the bookkeeping and reader threads run"
        " this much nicer (0 to 19) than the predictor; auto: 10 with --realtime, else 0",
    )
    device: str = Field(
        "auto",
        pattern=r"^(auto|cpu|cuda(:\d+)?)$",
        description="predictor and trainer: auto (the GPU when torch sees one), cpu or"
        " cuda[:N] (an error without one, never a silent fall back)",
    )
    foreground_threads: int = Field(
        1, gt=0, description="threads of the predictor (torch's, and ONNX Runtime's branch)"
    )
    traced_predictor: bool = Field(
        True,
        description="the predictor runs the encoder and flow as one TorchScript graph, traced"
        " once on the first frame (about 1 s) and reloaded at each snapshot",
    )
    predictor_runtime: PredictorRuntime = Field(
        "onnxruntime",
        description="what runs the local branch where the score is the branch's alone, on a"
        " CPU: onnxruntime (about half of torch's time, the same scores to 1e-7) or torch; a"
        " score that reads the encoder, and a GPU, stay on torch",
    )
    background_bookkeeping: bool | Literal["auto"] = Field(
        "auto",
        description="odometry, labeling, replay inserts and the viewer run on a thread of"
        " their own, off the path from frame to score (lockstep runs keep them inline); auto:"
        " on with --realtime, else off",
    )
    read_ahead: Annotated[int, Field(ge=0)] | Literal["auto"] = Field(
        "auto",
        description="frames a reader thread decodes ahead of the predictor (0: inline); auto:"
        " 4 with --realtime, else 0",
    )
    bookkeeping_queue: int = Field(
        20, gt=0, description="frames the bookkeeping thread may fall behind before push waits"
    )
    realtime_stale_s: float = Field(
        0.15, gt=0, description="--realtime: a frame this far behind the clock is not scored"
    )
    eval_window: int = Field(50, gt=1, description="frames of the running prequential metrics")
    eval_window_bins: int = Field(1000, gt=1, description="score bins of per-frame histograms")
    eval_window_row_bins: int = Field(
        50,
        gt=1,
        description="score bins per row of the per-frame histograms behind the running and"
        " tail within-row AUROC (memory: max(eval_window, eval_tail) x rows x bins x 2 counts)",
    )
    eval_location_grid: tuple[PositiveInt, PositiveInt] = Field(
        (24, 64),
        description="(rows, columns) of the pixels the prequential position-free AUROC"
        " samples, one at the centre of each cell: each location stays one pixel position,"
        " so a score of position alone still scores 0.5 (counting a cell's every pixel on"
        " its location let the 2-D position prior score 0.52 at 48 x 128 and 0.55 at 24 x"
        " 64 on the synthetic world); over 20 frames the 24 x 64 lattice's figure differed"
        " from the full frame's by 0.003 (standard deviation; 0.0016 over 50). Each frame"
        " is compared with the max(eval_window, eval_tail) frames before it: 0.7-1 ms a frame"
        " at 24 x 64, 1.8 at 32 x 96, 3.1 at 48 x 128 on 2 cores",
    )
    eval_tail: int = Field(100, gt=0, description="last frames of a segment reported apart")
    eval_save_every: int = Field(
        50,
        ge=0,
        description="frames between two saves of the prequential counts (RUN/prequential.npz),"
        " so that a killed run resumes its figures; fewer than labeling.horizon loses none;"
        " 0: at the end only",
    )
    recovery_auroc: float = Field(
        0.9, gt=0, le=1, description="running AUROC that counts as recovered after a change"
    )
    recovery_margin: float = Field(
        0.01,
        ge=0,
        description="recovery_to_tail_frames: the running AUROC counts as back at its"
        " segment's tail level within this margin",
    )
    recovery_window: int = Field(
        20,
        gt=1,
        description="frames of the short running within-row AUROC behind"
        " recovery_within_row_frames (the eval_window of 50 cannot show a recovery sooner"
        " than 50 frames after a change)",
    )
    seed: int = Field(0, description="seed of initialisation and augmentation")

    def paced(self, realtime: bool) -> OnlineConfig:
        """A copy with every ``auto`` pacing setting decided: paced to the sensor clock
        (``--realtime``, a vehicle) the foreground must never wait, while a stream that runs
        as fast as it can is better off giving the trainer the time."""
        choice = REALTIME_PACING if realtime else AS_FAST_PACING
        return self.model_copy(
            update={key: value for key, value in choice.items() if getattr(self, key) == "auto"}
        )


REALTIME_PACING = {
    "background_bookkeeping": True, "read_ahead": 4, "trainer_nice": 19, "background_nice": 10
}
AS_FAST_PACING = {
    "background_bookkeeping": False, "read_ahead": 0, "trainer_nice": 0, "background_nice": 0
}
