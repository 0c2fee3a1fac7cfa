"""Sensor sources, chosen by a spec string ``SCHEME:TARGET[?key=value&...]``.

One reader module per scheme (``kitti``, ``folder``, ``rellis``, ``rosbag`` with
``ros_messages``, ``synthetic/`` the procedural world), beside the ``Source`` interface and
frame selection (``base``), file readers (``io``) and class-id masks to ground truth
(``labels``). Each reader is imported only when used, so `info` on a KITTI drive does not
pay for rosbags or the synthetic renderer.
"""

from __future__ import annotations

import importlib
from collections import Counter
from urllib.parse import parse_qsl

from online_trav.config import Config
from online_trav.sources.base import FrameError, Selection, Source, SourceError

__all__ = ["FrameError", "Selection", "Source", "SourceError", "open_source", "parse_spec"]

DEFAULT_SOURCE = "synthetic:unpaved"

# scheme -> "module:function"; the function is open(target, params, config, selection)
READERS = {
    "kitti": "online_trav.sources.kitti:open_kitti",
    "folder": "online_trav.sources.folder:open_folder",
    "rellis": "online_trav.sources.rellis:open_rellis",
    "rosbag": "online_trav.sources.rosbag:open_rosbag",
    "synthetic": "online_trav.sources.synthetic:open_synthetic",
}


KEYS = {
    "kitti": ("rate",),
    "folder": ("images", "masks", "rate"),
    "rellis": (),
    "rosbag": ("image", "points", "info"),
    "synthetic": ("seed", "hazards"),
}
"""The query keys each kind takes: any other is refused (``kitti:DRIVE?rat=5`` had kept
the drive's 10 Hz without a word)."""


def parse_spec(spec: str) -> tuple[str, str, dict[str, str]]:
    """Split ``scheme:target?k=v&k2=v2`` into its parts; a SourceError names the spec and
    what is wrong (an unknown kind or key, a key given twice, nothing to open)."""
    if not spec.strip():
        raise SourceError(f"source {spec!r} is empty: give KIND:TARGET, e.g. {DEFAULT_SOURCE}")
    scheme, sep, rest = spec.partition(":")
    if not sep or scheme not in READERS:
        known = ", ".join(f"{s}:..." for s in READERS)
        raise SourceError(f"source {spec!r}: unknown kind {scheme!r}; expected one of {known}")
    target, _, query = rest.partition("?")
    if not target:
        raise SourceError(f"source {spec!r}: nothing after '{scheme}:'")
    counts = Counter(k for k, _ in parse_qsl(query, keep_blank_values=True))
    known = KEYS[scheme]
    unknown = [k for k in counts if k not in known]
    if unknown:
        takes = f"known: {', '.join(known)}" if known else f"{scheme}: takes no key"
        raise SourceError(f"source {spec!r}: unknown key {', '.join(map(repr, unknown))}; {takes}")
    twice = [k for k, n in counts.items() if n > 1]
    if twice:
        raise SourceError(f"source {spec!r}: key {', '.join(twice)} given more than once")
    return scheme, target, dict(parse_qsl(query, keep_blank_values=True))


def open_source(
    spec: str | None,
    config: Config | None = None,
    start: int = 0,
    stop: int | None = None,
    stride: int = 1,
) -> Source:
    """Open the source named by ``spec`` (default: the synthetic world) with a selection."""
    spec = DEFAULT_SOURCE if spec is None else spec
    scheme, target, params = parse_spec(spec)
    module_name, func_name = READERS[scheme].split(":")
    opener = getattr(importlib.import_module(module_name), func_name)
    selection = Selection(start, stop, stride)
    source = opener(target, params, config or Config(), selection)
    source.spec = spec
    selection.check_within(spec, source.raw_length())
    return source
