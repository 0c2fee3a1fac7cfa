"""The ``online-trav`` application and what its commands share: the options every command
takes, the one-line report of user errors, progress bars and summaries."""

from __future__ import annotations

import functools
import json
import logging
import socket
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Annotated, Any

import typer
from tqdm import tqdm
from tqdm.contrib.logging import logging_redirect_tqdm

from online_trav.config import ConfigError
from online_trav.sources import FrameError, SourceError

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Online self-supervised traversability learning for off-road vehicles.",
)

SOURCE_HELP = (
    "kitti:DIR | folder:DIR | rellis:DIR | rosbag:BAG?image=T&points=T[&info=T] | "
    "synthetic:PRESET[,PRESET...]\\[@N]\\[?seed=S&hazards=1]"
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


def check_viz(spec: str) -> None:
    """``--viz`` checked before anything starts, so that a bad one makes no folder: its
    form (``viz.parse_viz``), a recording's ``.rrd`` name, and a ``serve`` host that is an
    address of this machine (999.9.9.9 ended in ``[Errno -2] Name or service not known``,
    naming neither the option nor the host). Parent folders of a recording are made, as
    ``--out``'s are."""
    from online_trav.viz import parse_viz

    target = parse_viz(spec)
    if target.kind == "save" and target.path.suffix != ".rrd":
        raise ValueError(f"--viz {spec!r}: a rerun recording is a .rrd file; give save:PATH.rrd")
    if target.kind != "serve":
        return
    try:
        family, kind, _, _, address = socket.getaddrinfo(target.host, 0, type=socket.SOCK_STREAM)[0]
        with socket.socket(family, kind) as probe:
            probe.bind(address)
    except OSError as exc:
        raise ValueError(
            f"--viz {spec!r}: cannot serve on {target.host} ({exc.strerror or exc}); give an"
            f" address of this machine, e.g. serve:127.0.0.1:{target.port}"
        ) from None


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
