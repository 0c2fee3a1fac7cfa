"""A Zenoh session that takes part in a ROS 2 graph as rmw_zenoh does: one node, its
publishers and subscriptions, each announced by a liveliness token, data put with the
attachment rmw_zenoh's subscriptions require. Used by the node and by whoever plays
messages to it (the tests, ``tools/bench_ros2.py``)."""

from __future__ import annotations

import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from online_trav.ros2.interfaces import Interfaces
from online_trav.ros2.wire import (
    Attachment,
    NodeName,
    QoS,
    entity_gid,
    qualify,
    topic_keyexpr,
)

log = logging.getLogger(__name__)


class MissingExtra(ValueError):
    """The optional dependencies of the ROS 2 node are not installed."""


def import_zenoh():
    """The ``zenoh`` module, or one clear line on how to get it."""
    try:
        import xxhash  # noqa: F401  (entity GIDs)
        import zenoh
    except ImportError as exc:
        raise MissingExtra(
            f"the ROS 2 node needs eclipse-zenoh and xxhash ({exc.name} is missing):"
            " pip install -e '.[ros2]'"
        ) from None
    return zenoh


def session_config(connect: list[str], listen: list[str]) -> str:
    """A peer's configuration as rmw_zenoh's default session config sets it up: peer mode,
    the router (or peers) to connect to, gossip scouting on, multicast scouting off,
    timestamps on (the publication caches of transient-local topics need them)."""
    return json.dumps(
        {
            "mode": "peer",
            "connect": {"endpoints": list(connect)},
            "listen": {"endpoints": list(listen)},
            "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": True}},
            "timestamping": {"enabled": {"router": True, "peer": True, "client": False}},
        }
    )


@dataclass
class Received:
    """One sample as a subscription callback gets it."""

    key: str
    payload: bytes
    attachment: Attachment | None
    arrival: float  # time.monotonic() when it came in


class Publisher:
    """One topic's Zenoh publisher with its token, putting CDR with rmw_zenoh's attachment."""

    def __init__(self, participant: Participant, key: str, token: str, qos: QoS) -> None:
        zenoh = participant.zenoh
        reliability = (
            zenoh.Reliability.RELIABLE if qos.reliability == "reliable"
            else zenoh.Reliability.BEST_EFFORT
        )
        self.key = key
        self.gid = entity_gid(token)
        self.sequence = 0
        options = {"reliability": reliability, "congestion_control": zenoh.CongestionControl.DROP}
        if qos.durability == "transient_local":  # a cache that late subscriptions query
            self._publisher = zenoh.ext.declare_advanced_publisher(
                participant.session,
                key,
                cache=zenoh.ext.CacheConfig(max_samples=qos.depth),
                publisher_detection=True,
                **options,
            )
        else:
            self._publisher = participant.session.declare_publisher(key, **options)

    def put(self, payload: bytes) -> None:
        self.sequence += 1  # rmw_zenoh's first publication is number 1
        attachment = Attachment(self.sequence, time.time_ns(), self.gid).encode()
        self._publisher.put(payload, attachment=attachment)

    def undeclare(self) -> None:
        self._publisher.undeclare()


class Participant:
    """One ROS 2 node on a Zenoh session of its own."""

    def __init__(
        self,
        name: str,
        interfaces: Interfaces,
        domain_id: int = 0,
        namespace: str = "/",
        connect: list[str] | tuple[str, ...] = ("tcp/localhost:7447",),
        listen: list[str] | tuple[str, ...] = ("tcp/localhost:0",),
    ) -> None:
        self.zenoh = zenoh = import_zenoh()
        self.interfaces = interfaces
        self.session = zenoh.open(zenoh.Config.from_json5(session_config(connect, listen)))
        # rmw_zenoh numbers a context's nodes and entities from one counter: the node is 0
        self.name = NodeName(domain_id, str(self.session.zid()), 0, name, namespace)
        self._next_id = 1
        self._declared: list[Any] = [self.session.liveliness().declare_token(self.name.token())]

    def topic(self, topic: str) -> str:
        return qualify(topic, self.name.namespace, self.name.name)

    def _entity(self, kind, topic: str, ros_type: str, qos: QoS) -> tuple[str, str, str]:
        """(fully qualified topic, data key, liveliness token) of a new entity, announced."""
        full = self.topic(topic)
        dds, hashed = self.interfaces.dds_name(ros_type), self.interfaces.type_hash(ros_type)
        token = self.name.entity_token(self._next_id, kind, full, dds, hashed, qos)
        self._next_id += 1
        self._declared.append(self.session.liveliness().declare_token(token))
        return full, topic_keyexpr(self.name.domain_id, full, dds, hashed), token

    def publisher(self, topic: str, ros_type: str, qos: QoS) -> Publisher:
        _, key, token = self._entity("MP", topic, ros_type, qos)
        publisher = Publisher(self, key, token, qos)
        self._declared.append(publisher)
        return publisher

    def subscribe(
        self,
        topic: str,
        ros_type: str,
        qos: QoS,
        callback: Callable[[Received], None],
        any_type: bool = False,
    ) -> None:
        """Subscribe with a token for ``ros_type``. The data key takes any type hash (a
        publisher of another distribution still matches), and with ``any_type`` any message
        type too (the callback reads the type from the key). A transient-local subscription
        also asks late publishers' caches for their history, as rmw_zenoh's does."""
        full, _, _ = self._entity("MS", topic, ros_type, qos)
        dds = "*" if any_type else self.interfaces.dds_name(ros_type)
        key = topic_keyexpr(self.name.domain_id, full, dds, "*")

        def on_sample(sample) -> None:
            arrival = time.monotonic()
            raw = sample.attachment
            try:
                attachment = Attachment.decode(raw.to_bytes()) if raw is not None else None
            except ValueError as exc:
                log.warning("%s: %s", sample.key_expr, exc)
                attachment = None
            callback(Received(str(sample.key_expr), sample.payload.to_bytes(), attachment, arrival))

        if qos.durability == "transient_local":
            ext = self.zenoh.ext
            subscriber = ext.declare_advanced_subscriber(
                self.session,
                key,
                on_sample,
                history=ext.HistoryConfig(detect_late_publishers=True, max_samples=qos.depth),
                subscriber_detection=True,
            )
        else:
            subscriber = self.session.declare_subscriber(key, on_sample)
        self._declared.append(subscriber)

    def close(self) -> None:
        """Withdraw every token (the graph forgets the node) and close the session."""
        for entity in reversed(self._declared):
            entity.undeclare()
        self._declared.clear()
        self.session.close()
