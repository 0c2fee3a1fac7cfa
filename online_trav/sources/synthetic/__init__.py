"""Procedural off-road world with exact ground truth: the built-in default source.

Spec ``synthetic:PRESET[,PRESET...][@N][?seed=S&hazards=1]``; see ``source.py``.
"""

from online_trav.sources.synthetic.source import SyntheticSource, open_synthetic

__all__ = ["SyntheticSource", "open_synthetic"]
