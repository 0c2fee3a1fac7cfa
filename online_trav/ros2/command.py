"""``online-trav ros2``: the node's life, from start-up to the final checkpoint and summary
(as ``stream`` ends a run)."""

from __future__ import annotations

import logging
import re
import signal
from pathlib import Path

from online_trav.config import Config, load_config
from online_trav.ros2 import names

log = logging.getLogger(__name__)


class StopOnSignal:
    """SIGINT and SIGTERM stop the node between two frames; a second one interrupts."""

    def __init__(self, node) -> None:
        self.node = node
        self.received: str | None = None

    def __call__(self, signum: int, frame) -> None:
        name = signal.Signals(signum).name
        if self.received is not None:
            raise KeyboardInterrupt(name)
        self.received = name
        self.node.stop()


def run_node(
    image: str,
    points: str,
    camera_info: str | None,
    config: Path | None,
    overrides: list[str],
    init: Path | None,
    out: Path | None,
    resume: Path | None,
    domain_id: int | None,
    connect: list[str] | None,
    viz: str,
    learn: bool,
) -> dict:
    """Run the node until a signal; returns the summary (also in the run folder). Its names,
    domain and endpoints are checked before anything starts, and it holds its run folder
    as ``stream`` does; a Zenoh error is one line."""
    from online_trav.online.run_folder import live_run_folder, owned_run
    from online_trav.ros2.participant import import_zenoh

    zenoh = import_zenoh()  # the missing extra is one error line, before anything starts
    cfg = load_config(config, overrides)
    topics = {"--image": image, "--points": points, "--camera-info": camera_info}
    for option, topic in topics.items():
        if topic is not None:
            names.check_topic(topic, option)
    domain = names.domain_id(domain_id, cfg.ros2.domain_id)
    for endpoint in connect or ():
        names.check_endpoint(endpoint, "--connect")
    run_dir = live_run_folder(out, resume, learn, "ros2")
    with owned_run(run_dir, resume is not None, "ros2"):
        try:
            return _serve(cfg, (image, points, camera_info), domain, connect, run_dir, init, viz,
                          learn, resume is not None)
        except zenoh.ZError as exc:
            raise ValueError(f"ros2: Zenoh: {zenoh_error_line(exc)}") from None


def zenoh_error_line(exc: Exception) -> str:
    """A Zenoh error's first line without the Rust source location it ends with."""
    lines = str(exc).strip().splitlines() or [type(exc).__name__]
    return re.sub(r"\s+at \S+\.rs:\d+\.?$", "", lines[0])


def _serve(
    cfg: Config,
    topics: tuple[str, str, str | None],
    domain_id: int,
    connect: list[str] | None,
    run_dir: Path | None,
    init: Path | None,
    viz: str,
    learn: bool,
    resume: bool,
) -> dict:
    """The node and its session from start-up to the final checkpoint and summary."""
    from online_trav.online.session import Session
    from online_trav.ros2.node import TraversabilityNode
    from online_trav.viz import open_viewer

    node = TraversabilityNode(cfg, *topics, domain_id, connect)
    stopper = StopOnSignal(node)
    earlier = {s: signal.signal(s, stopper) for s in (signal.SIGINT, signal.SIGTERM)}
    interrupted = None
    try:
        session = Session(
            cfg, run_dir, open_viewer(viz, cfg.viz), learn=learn, resume=resume, init=init,
            realtime=True,
        )
        log.warning(
            "ros2: node /%s on domain %d; %s", node.participant.name.name,
            node.participant.name.domain_id,
            ", ".join(f"{role} {topic}" for role, topic in node.topics.items()),
        )
        try:
            node.run(session)
        except KeyboardInterrupt as exc:
            interrupted = str(exc)
        finally:
            interrupted = interrupted or stopper.received
            summary = session.close(extra={"interrupted": interrupted, **node.summary()})
    finally:
        node.close()
        for signum, handler in earlier.items():
            signal.signal(signum, handler)
    return summary
