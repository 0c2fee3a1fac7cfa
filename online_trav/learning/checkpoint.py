"""One-file checkpoints: config, weights, optimiser state, step, and the package version,
so that a run can resume and a model can be scored without its original config file."""

from __future__ import annotations

import importlib.metadata
import logging
import pickle
import re
import warnings
import zipfile
from pathlib import Path

import torch
from pydantic import ValidationError

from online_trav.config import Config, ConfigError
from online_trav.config.loading import format_validation
from online_trav.files import read_json, replaced
from online_trav.model import TravModel

FORMAT = 1
ADVICE = "give a checkpoint written by `online-trav train` or `stream`"
"""What to do about a checkpoint that cannot be used, where the caller knows no better."""
FOREIGN_SETTINGS = "made by another version of online-trav? give a checkpoint of this one"
RESUME_ADVICE = (
    "restore it, or remove it to resume from the run's stored frames with fresh weights"
)

log = logging.getLogger(__name__)


def package_version() -> str:
    try:
        return importlib.metadata.version("online-trav")
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def save_checkpoint(
    path: str | Path, weights: dict[str, torch.Tensor], config: Config, **state
) -> None:
    """Write atomically (temporary file, then rename) so an interrupted save never leaves a
    broken checkpoint behind, and a failed one (a full disk) no temporary file either;
    ``state`` holds step, epoch, optimizer, scheduler, ..."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    payload = {
        "format": FORMAT,
        "version": package_version(),
        "config": config.model_dump(mode="json"),
        "model": weights,
        **state,
    }
    try:
        with replaced(path) as tmp:
            torch.save(payload, tmp)
    except RuntimeError as exc:  # torch's words for a full disk: "unexpected pos 704 vs 598"
        raise OSError(f"{path}: could not write the checkpoint (a full disk?): {exc}") from None


def _load_failure(exc: Exception) -> str:
    """The telling part of a torch.load error: its weights_only messages open with advice to
    load without that protection, which is not ours to take; an OSError's (a truncated
    file) says so."""
    if isinstance(exc, OSError):
        return f"truncated or corrupt: {exc.strerror or exc}"
    text = str(exc).strip()
    found = re.search(r"WeightsUnpickler error:\s*(.+?)(?:\.\s|\n\n|$)", text, re.S)
    return (found.group(1) if found else text.split(". ")[0]).strip() or type(exc).__name__


def load_checkpoint(path: str | Path, advice: str = ADVICE) -> dict:
    """The raw checkpoint dict; raises naming the file when it is missing, a folder,
    unreadable (truncated: ``[Errno 22] Invalid argument``), foreign or holds weights that
    are not finite (a NaN checkpoint scored AUROC 0.5 and stopped learning after 5 steps).
    ``advice`` ends each error: what the user can do.

    ``weights_only`` loading: a checkpoint from elsewhere holds tensors and plain values,
    never code that unpickling would run; anything else is a ValueError naming the file."""
    path = Path(path)
    if path.is_dir():
        found = ", ".join(sorted(p.name for p in path.glob("*.pt"))[:3]) or "none"
        raise ValueError(
            f"checkpoint {path} is a folder: give the checkpoint file in it (.pt files: {found})"
        )
    if not path.is_file():
        raise FileNotFoundError(f"checkpoint {path} does not exist")
    try:
        with warnings.catch_warnings():  # torch's two lines on a plain pickle's protocol
            warnings.simplefilter("ignore", UserWarning)
            payload = torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, zipfile.BadZipFile, RuntimeError, EOFError, ValueError,
            OSError) as exc:
        raise ValueError(
            f"checkpoint {path} is not a readable torch checkpoint ({_load_failure(exc)});"
            f" {advice}"
        ) from None
    if not isinstance(payload, dict) or payload.get("format") != FORMAT:
        raise ValueError(
            f"checkpoint {path} is not an online-trav checkpoint (format {FORMAT}); {advice}"
        )
    _check_finite(path, payload, advice)
    return payload


def _check_finite(path: Path, payload: dict, advice: str) -> None:
    """Weights (and a running average's) that are all finite, or a ValueError naming the
    file, how many are not and the first tensor that holds one."""
    bad: dict[str, int] = {}
    for group in (payload.get("model"), (payload.get("average") or {}).get("model")):
        for name, tensor in (group if isinstance(group, dict) else {}).items():
            if isinstance(tensor, torch.Tensor) and tensor.is_floating_point():
                count = int((~torch.isfinite(tensor)).sum())
                if count:
                    bad[name] = count
    if bad:
        first = next(iter(bad))
        raise ValueError(
            f"checkpoint {path}: {sum(bad.values())} weights are not finite (NaN or inf;"
            f" first in {first}), so it can neither score nor learn; {advice}"
        )


def scoring_weights(path: str | Path) -> tuple[dict[str, torch.Tensor], Config]:
    """The weights a checkpoint scores with (an online run's running average, else its
    weights) and the config it was made with: what ``--init`` starts from."""
    payload = load_checkpoint(path)
    average = payload.get("average")
    weights = average["model"] if average else payload["model"]
    return weights, made_with(payload["config"], f"checkpoint {path}", FOREIGN_SETTINGS)


# settings added after checkpoints were written, with the value the older files were made
# with where it differs from today's default
ADDED_SETTINGS = {
    ("model", "width"): 1.0,
    ("model", "readout"): "centre",
    ("model", "location_rank_weight"): 0.0,
    ("model", "padding"): "zeros",
    ("model", "dense_weight"): 0.0,
    ("model", "pu_weight"): 0.0,
    ("model", "local_weight"): 0.0,
}


def made_with(saved: dict, origin: str, advice: str) -> Config:
    """The config a checkpoint was made with; what it predates keeps its old meaning. A
    setting it cannot hold is a ConfigError naming ``origin`` (the file) and the key, as
    ``--set``'s errors do, instead of pydantic's many-line dump, and ending in ``advice``."""
    saved = {section: dict(values) for section, values in saved.items()}
    for (section, key), value in ADDED_SETTINGS.items():
        saved.setdefault(section, {}).setdefault(key, value)
    try:
        return Config.model_validate(saved)
    except ValidationError as exc:
        raise ConfigError(f"{format_validation(exc, origin)}; {advice}") from None


# model settings that only weigh or shape the losses: a warm start takes them from the
# config it runs with; every other model setting (the architecture and its input scaling)
# from the checkpoint, since the weights only mean something with those
LOSS_SETTINGS = (
    "prototype_temperature",
    "sinkhorn_iterations",
    "sinkhorn_epsilon",
    "logdet_weight",
    "unlabeled_loss",
    "row_rank_weight",
    "location_rank_weight",
    "pu_weight",
    "pu_prior",
    "dense_weight",
    "dense_temperature",
    "dense_radius_cells",
    "row_rank_temperature",
    "contrastive_temperature",
)


def with_architecture(config: Config, trained: Config, what: str) -> Config:
    """``config`` with the architecture of the config a checkpoint was made with (its
    model section but for the loss settings, which stay ``config``'s); ``what`` names the
    checkpoint in the warning when they differ."""
    losses = {k: getattr(config.model, k) for k in LOSS_SETTINGS}
    wanted = trained.model.model_copy(update={"weights": None, **losses})
    if wanted != config.model.model_copy(update={"weights": None}):
        log.warning("%s: using the model architecture it was trained with", what)
    return config.model_copy(update={"model": wanted})


def init_weights(config: Config, path: str | Path) -> tuple[dict[str, torch.Tensor], Config]:
    """A warm start: the checkpoint's scoring weights, and ``config`` with its
    architecture."""
    weights, trained = scoring_weights(path)
    return weights, with_architecture(config, trained, f"--init {path}")


def resume_config(config: Config, path: str | Path) -> Config:
    """``config`` with the architecture of a run's own checkpoint: a resumed run without
    the original ``--set`` model sizes ended in a ``size mismatch`` traceback."""
    saved = load_checkpoint(path, RESUME_ADVICE)["config"]
    trained = made_with(saved, f"checkpoint {path}", FOREIGN_SETTINGS)
    return with_architecture(config, trained, f"--resume {path}")


def resume_model_file(config: Config, path: Path) -> Config:
    """``config`` with the architecture a run folder's ``model.json`` records: what a run
    killed before its first checkpoint stored its frames and features with."""
    advice = "restore or fix it: it holds the model settings of the run's stored frames"
    trained = made_with({"model": read_json(path)}, str(path), advice)
    return with_architecture(config, trained, f"--resume {path}")


def load_model(path: str | Path, device: str | torch.device = "cpu") -> tuple[TravModel, Config]:
    """The trained model (eval mode) and the config it was trained with. An online
    checkpoint gives the weights its predictor scored with: the running average."""
    weights, config = scoring_weights(path)
    # the weights are in the checkpoint: do not look for the original backbone file
    model = TravModel(config.model.model_copy(update={"weights": None}))
    model.load_state_dict(weights)
    return model.to(device).eval(), config
