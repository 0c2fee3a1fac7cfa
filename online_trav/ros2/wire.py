"""rmw_zenoh's wire format, without Zenoh: key expressions, liveliness tokens, the QoS
chunk, the publication attachment and the entity GID.

This is what lets a ROS 2 system see this process as one of its own nodes. The format is
that of ``ros2/rmw_zenoh`` (``docs/design.md``, "Topic and Service name mapping to Zenoh key
expressions", "Graph Cache" and "Publishers"; ``rmw_zenoh_cpp/src/detail/liveliness_utils.cpp``
and ``attachment_helpers.cpp``), written here from that description.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Literal

ADMIN_SPACE = "@ros2_lv"
SLASH_REPLACEMENT = "%"
GID_SIZE = 16
# sequence number and source timestamp (int64, little-endian), the GID's length, the GID
_ATTACHMENT = struct.Struct(f"<qqB{GID_SIZE}s")
ATTACHMENT_SIZE = _ATTACHMENT.size

EntityKind = Literal["NN", "MP", "MS"]
"""Node, message publisher, message subscription (services are not used here)."""

# rmw's enum values as they appear in the QoS chunk
_RELIABILITY = {"reliable": 1, "best_effort": 2}
_DURABILITY = {"transient_local": 1, "volatile": 2}
# rmw_zenoh's defaults (qos.cpp): a field equal to its default is left empty in the chunk
_DEFAULT_RELIABILITY, _DEFAULT_DURABILITY, _DEFAULT_DEPTH = "reliable", "volatile", 42


@dataclass(frozen=True)
class QoS:
    """The QoS settings this node uses; history is always keep-last, and deadline, lifespan
    and liveliness stay at their defaults (rmw_zenoh implements none of them)."""

    reliability: Literal["reliable", "best_effort"] = "reliable"
    durability: Literal["volatile", "transient_local"] = "volatile"
    depth: int = 10

    def keyexpr(self) -> str:
        """The compact chunk of a liveliness token: ``reliability:durability:history,depth:
        deadline:lifespan:liveliness``, every default left empty."""
        reliability = (
            "" if self.reliability == _DEFAULT_RELIABILITY else str(_RELIABILITY[self.reliability])
        )
        durability = (
            "" if self.durability == _DEFAULT_DURABILITY else str(_DURABILITY[self.durability])
        )
        depth = "" if self.depth == _DEFAULT_DEPTH else str(self.depth)
        return f"{reliability}:{durability}:,{depth}:,:,:,,"


SENSOR_DATA = QoS("best_effort", "volatile", 5)
"""rclcpp's sensor-data profile, what camera and LiDAR drivers publish with."""
TF_STATIC = QoS("reliable", "transient_local", 1)
"""What tf2's static broadcaster publishes with and its listeners subscribe with."""


def mangle(name: str) -> str:
    """A name as one key chunk: every ``/`` becomes ``%``."""
    return name.replace("/", SLASH_REPLACEMENT)


def qualify(topic: str, namespace: str = "/", node: str = "") -> str:
    """The fully qualified name of a topic: relative names go under the namespace, ``~``
    under the node."""
    base = namespace.rstrip("/")
    if topic.startswith("~"):
        topic = f"{base}/{node}{topic[1:]}"
    elif not topic.startswith("/"):
        topic = f"{base}/{topic}"
    return topic


def dds_type_name(ros_type: str) -> str:
    """``sensor_msgs/msg/Image`` as DDS (and so rmw_zenoh) spells it:
    ``sensor_msgs::msg::dds_::Image_``."""
    package, kind, name = ros_type.split("/")
    return f"{package}::{kind}::dds_::{name}_"


def ros_type_name(dds_type: str) -> str:
    """The inverse of ``dds_type_name``."""
    package, kind, _, name = dds_type.split("::")
    return f"{package}/{kind}/{name.removesuffix('_')}"


def topic_keyexpr(domain_id: int, topic: str, dds_type: str, type_hash: str) -> str:
    """The key a topic's data is put on: ``<domain>/<topic>/<type>/<type hash>``, the topic
    without its leading and trailing slash."""
    name = topic[1:] if topic.startswith("/") else topic
    name = name[:-1] if name.endswith("/") else name
    return f"{domain_id}/{name}/{dds_type}/{type_hash}"


@dataclass(frozen=True)
class NodeName:
    """Who a node is in the ROS graph."""

    domain_id: int
    zid: str  # the Zenoh session id, as Zenoh prints it
    node_id: int
    name: str
    namespace: str = "/"
    enclave: str = "/"

    def token(self) -> str:
        """The node's liveliness token (entity id = node id)."""
        return self._prefix(self.node_id, "NN")

    def entity_token(
        self,
        entity_id: int,
        kind: EntityKind,
        topic: str,
        dds_type: str,
        type_hash: str,
        qos: QoS,
    ) -> str:
        """The liveliness token of one of the node's publishers or subscriptions; ``topic``
        fully qualified."""
        return "/".join(
            [
                self._prefix(entity_id, kind),
                mangle(topic),
                mangle(dds_type),
                mangle(type_hash),
                qos.keyexpr(),
            ]
        )

    def _prefix(self, entity_id: int, kind: EntityKind) -> str:
        parts = [
            ADMIN_SPACE,
            str(self.domain_id),
            self.zid,
            str(self.node_id),
            str(entity_id),
            kind,
            mangle(self.enclave),
            mangle(self.namespace),
            mangle(self.name),
        ]
        return "/".join(parts)


def graph_keyexpr(domain_id: int) -> str:
    """Every liveliness token of a domain."""
    return f"{ADMIN_SPACE}/{domain_id}/**"


def entity_gid(token: str) -> bytes:
    """An entity's 16-byte GID: XXH3-128 of its liveliness token, the low 64 bits first,
    each half in little-endian byte order (as rmw_zenoh copies them on x86 and ARM)."""
    import xxhash

    digest = xxhash.xxh3_128_intdigest(token.encode())
    return (digest & (2**64 - 1)).to_bytes(8, "little") + (digest >> 64).to_bytes(8, "little")


@dataclass(frozen=True)
class Attachment:
    """What rmw_zenoh attaches to every publication; its subscriptions drop a sample without
    one."""

    sequence_number: int
    source_timestamp_ns: int
    gid: bytes

    def encode(self) -> bytes:
        return _ATTACHMENT.pack(
            self.sequence_number, self.source_timestamp_ns, GID_SIZE, self.gid
        )

    @classmethod
    def decode(cls, data: bytes) -> Attachment:
        if len(data) != ATTACHMENT_SIZE:
            raise ValueError(f"attachment of {len(data)} bytes, expected {ATTACHMENT_SIZE}")
        sequence, stamp, size, gid = _ATTACHMENT.unpack(data)
        if size != GID_SIZE:
            raise ValueError(f"attachment GID of {size} bytes, expected {GID_SIZE}")
        return cls(sequence, stamp, gid)
