"""The names and addresses a ROS 2 node is given, checked before it starts: topic, node and
namespace names by ROS 2's naming rules (design.ros2.org, "Topic and Service name
mapping to DDS"), the domain id in ROS 2's range, Zenoh endpoints as ``PROTO/HOST:PORT``.

An empty ``--image`` or ``--points //pts`` ended in a ``zenoh.ZError`` traceback with the
run folder left behind, ``--connect tcp/localhost:99999`` and ``--domain-id 300`` were
taken and the node waited for nothing. Each check raises a ValueError naming the option.
"""

from __future__ import annotations

import ipaddress
import os
import re

MAX_DOMAIN_ID = 232
"""ROS 2's largest domain id (rmw_zenoh derives its key prefix from it)."""
MAX_PORT = 65535
DOMAIN_VARIABLE = "ROS_DOMAIN_ID"
TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")
LABEL = r"[A-Za-z0-9]([A-Za-z0-9-]*[A-Za-z0-9])?"
HOSTNAME = re.compile(rf"{LABEL}(\.{LABEL})*")
HOST_PORT = ("tcp", "udp", "tls", "quic", "ws")
"""Zenoh's protocols whose address is HOST:PORT."""
PATHS = ("unixsock-stream",)
"""Zenoh's protocols whose address is a file path."""


def _given(option: str, value: object) -> str:
    """``--image '/x'``, or ``'/x'`` where a config key's error line names the key."""
    shown = repr(value) if isinstance(value, str) else str(value)
    return f"{option} {shown}" if option else shown


def _path_problem(name: str) -> str | None:
    """What breaks the rules in a slash-separated name (a topic without its ``~``, a
    namespace), or None."""
    if not name:
        return "is empty"
    bad = sorted(set(re.sub(r"[A-Za-z0-9_/]", "", name)))
    if bad:
        return f"holds {''.join(bad)!r}: only letters, digits, '_' and '/' are allowed"
    if "//" in name:
        return "holds '//'"
    if "__" in name:
        return "holds '__'"
    if len(name) > 1 and name.endswith("/"):
        return "ends in '/'"
    tokens = [t for t in name.split("/") if t]
    if any(not TOKEN.fullmatch(t) for t in tokens):
        return "has a part that starts with a digit"
    return None


def check_topic(name: str, option: str) -> str:
    """``name`` as a topic name ROS 2 allows: absolute, relative, or under the node
    (``~`` or ``~/...``); ValueError naming ``option``."""
    problem = _topic_problem(name)
    if problem is not None:
        raise ValueError(f"{_given(option, name)}: not a ROS 2 topic name ({problem})")
    return name


def _topic_problem(name: str) -> str | None:
    if name == "~":
        return None
    if name.startswith("~"):
        if not name.startswith("~/"):
            return "'~' must be followed by '/'"
        name = name[1:]
    if name and not name.strip("/"):
        return "names no topic"
    return _path_problem(name)


def check_namespace(name: str, option: str) -> str:
    """``name`` as a namespace: ``/`` or ``/a/b``."""
    problem = _path_problem(name)
    if problem is None and not name.startswith("/"):
        problem = "must start with '/'"
    if problem is not None:
        raise ValueError(f"{_given(option, name)}: not a ROS 2 namespace ({problem})")
    return name


def check_node_name(name: str, option: str) -> str:
    """``name`` as a node name: letters, digits and '_', not starting with a digit."""
    if not TOKEN.fullmatch(name) or "__" in name:
        raise ValueError(
            f"{_given(option, name)}: not a ROS 2 node name (letters, digits and single '_',"
            " not starting with a digit)"
        )
    return name


def check_domain_id(value: int, option: str) -> int:
    if not 0 <= value <= MAX_DOMAIN_ID:
        raise ValueError(f"{_given(option, value)}: a ROS 2 domain id is 0 to {MAX_DOMAIN_ID}")
    return value


def domain_id(given: int | None, setting: int | None) -> int:
    """The node's domain: ``--domain-id``, else ``ros2.domain_id``, else $ROS_DOMAIN_ID,
    else 0; each checked, naming where it came from."""
    if given is not None:
        return check_domain_id(given, "--domain-id")
    if setting is not None:
        return check_domain_id(setting, "ros2.domain_id")
    text = os.environ.get(DOMAIN_VARIABLE, "").strip()
    if not text:
        return 0
    if not text.isdigit():
        raise ValueError(
            f"${DOMAIN_VARIABLE}={text!r}: a ROS 2 domain id is 0 to {MAX_DOMAIN_ID}"
        )
    return check_domain_id(int(text), f"${DOMAIN_VARIABLE}")


def check_endpoint(endpoint: str, option: str, listening: bool = False) -> str:
    """``endpoint`` as Zenoh takes it: ``PROTO/HOST:PORT`` (tcp, udp, tls, quic, ws; port 1
    to 65535, 0 too where ``listening``: any free one), or ``unixsock-stream/PATH``; a
    ``?config`` or ``#metadata`` tail is left to Zenoh."""
    protocol, slash, address = re.split(r"[?#]", endpoint, maxsplit=1)[0].partition("/")
    known = ", ".join(f"{p}/..." for p in (*HOST_PORT, *PATHS))
    if not slash or protocol not in (*HOST_PORT, *PATHS):
        problem = f"expected PROTO/HOST:PORT with PROTO one of {known}"
    elif protocol in PATHS:
        problem = None if address else "no path after the protocol"
    else:
        problem = _host_port_problem(address, listening)
    if problem is not None:
        raise ValueError(f"{_given(option, endpoint)}: not a Zenoh endpoint ({problem})")
    return endpoint


def _host_port_problem(address: str, listening: bool) -> str | None:
    host, colon, port = address.rpartition(":")
    lowest = 0 if listening else 1
    if not colon or not port.isdigit() or not lowest <= int(port) <= MAX_PORT:
        return f"expected HOST:PORT with a port of {lowest} to {MAX_PORT}"
    if host.startswith("[") and host.endswith("]"):
        try:
            ipaddress.IPv6Address(host[1:-1])
        except ValueError:
            return f"{host} is not an IPv6 address"
        return None
    if not HOSTNAME.fullmatch(host):
        return f"{host or 'an empty host'} is not a host name or address ([IPv6] in brackets)"
    if host.replace(".", "").isdigit():
        try:
            ipaddress.IPv4Address(host)
        except ValueError:
            return f"{host} is not an IPv4 address"
    return None
