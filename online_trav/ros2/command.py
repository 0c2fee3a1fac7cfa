"""``online-trav ros2``: the node's life, from start-up to the final checkpoint and summary
(as ``stream`` ends a run)."""

from __future__ import annotations

import logging
import signal
from pathlib import Path

from online_trav.config import load_config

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
    """Run the node until a signal; returns the summary (also in the run folder)."""
    from online_trav.ros2.participant import import_zenoh

    import_zenoh()  # the missing extra is one error line, before anything starts
    from online_trav.online.run_folder import live_run_folder, owned_run
    from online_trav.online.session import Session
    from online_trav.ros2.node import TraversabilityNode
    from online_trav.viz import open_viewer

    run_dir = live_run_folder(out, resume, learn, "ros2")
    cfg = load_config(config, overrides)
    with owned_run(run_dir, resume is not None, "ros2"):  # held for the node's life
        node = TraversabilityNode(cfg, image, points, camera_info, domain_id, connect)
        stopper = StopOnSignal(node)
        earlier = {s: signal.signal(s, stopper) for s in (signal.SIGINT, signal.SIGTERM)}
        interrupted = None
        try:
            session = Session(
                cfg, run_dir, open_viewer(viz, cfg.viz), learn=learn, resume=resume is not None,
                init=init, realtime=True,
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
