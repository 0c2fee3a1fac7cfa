"""online.device: auto, cpu or cuda for the predictor and the trainer. Without a GPU the
device logic still runs: the choice is resolved once, a CUDA request on a machine without
one is an error (never a silent CPU run), and every part of the live system lands on the
trainer's device. With a GPU the last test streams on it."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from typer.testing import CliRunner

from online_trav.cli import app
from online_trav.config import ConfigError, load_config
from online_trav.learning.device import resolve_device
from online_trav.online.session import Session
from online_trav.sources import open_source

sys.path.insert(0, str(Path(__file__).parent))
from test_online import SOURCE, TINY, tiny  # noqa: E402


def test_auto_takes_the_gpu_only_when_torch_sees_one(monkeypatch):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_device("auto") == torch.device("cpu")
    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    assert resolve_device("auto") == torch.device("cuda")
    assert resolve_device("cuda:1") == torch.device("cuda", 1)
    assert resolve_device("cpu") == torch.device("cpu")


def test_cuda_without_a_gpu_is_an_error_not_a_cpu_run(monkeypatch, tmp_path):
    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    for name in ("cuda", "cuda:0"):
        with pytest.raises(ValueError, match=f"online.device={name}.*sees no CUDA device"):
            resolve_device(name)
    with pytest.raises(ValueError, match="sees no CUDA device"):
        Session(tiny("online.device=cuda", "online.lockstep=1"), tmp_path / "run")
    sets = [a for s in [*TINY, "online.device=cuda"] for a in ("--set", s)]
    result = CliRunner().invoke(
        app, ["stream", SOURCE, "--stop", "2", "--out", str(tmp_path / "cli"), *sets]
    )
    assert result.exit_code == 2 and "error: online.device=cuda" in result.output


def test_a_device_name_that_is_none_of_them_names_the_key():
    with pytest.raises(ConfigError, match="online.device"):
        load_config(None, ["online.device=gpu"])


def _devices(module: torch.nn.Module) -> set[torch.device]:
    return {p.device for p in module.parameters()} | {b.device for b in module.buffers()}


def test_every_part_of_the_live_system_lands_on_the_resolved_device(tmp_path):
    config = tiny(  # a blend: the predictor runs the traced encoder, which must move too
        "online.device=cpu", "online.lockstep=1", "online.lockstep_encoder=0.5",
        "model.local_share=0.5",
    )
    session = Session(config, tmp_path / "run")
    trainer = session.trainer
    for frame in open_source(SOURCE, config, stop=14):
        prediction = session.push(frame)
    assert trainer.device == torch.device("cpu") and trainer.encoder_steps > 0
    assert _devices(trainer.model) == _devices(trainer.average.model) == {trainer.device}
    assert _devices(session.predictor.model) == {trainer.device}
    assert _devices(session.predictor.cells.graph) == {trainer.device}  # its traced graph
    assert isinstance(prediction.score, np.ndarray)  # handed back on the host
    session.close()


@pytest.mark.skipif(not torch.cuda.is_available(), reason="needs a CUDA device")
def test_stream_on_the_gpu(tmp_path):
    config = tiny(  # a blend: the predictor runs the traced encoder, which must move too
        "online.device=cuda", "online.lockstep=1", "online.lockstep_encoder=0.5",
        "model.local_share=0.5",
    )
    session = Session(config, tmp_path / "run")
    for frame in open_source(SOURCE, config, stop=14):
        prediction = session.push(frame)
    assert _devices(session.predictor.model) == {torch.device("cuda", 0)}
    assert _devices(session.predictor.cells.graph) == {torch.device("cuda", 0)}
    assert session.trainer.encoder_steps > 0 and np.isfinite(prediction.score).all()
    session.close()
