"""Replay memory: a bounded, persistent store of labeled frames for continual learning.

It knows nothing of models: it stores images, PU masks and their metadata, and hands back
mixed samples of new and old frames.
"""

from replay.memory import ReplayMemory
from replay.record import Derived, ReplayItem

__all__ = ["Derived", "ReplayItem", "ReplayMemory"]
