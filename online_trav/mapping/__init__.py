"""The traversability grid around the vehicle: each scored frame's LiDAR points, with the
score of their pixel, fused into a rolling 2-D grid in the odometry frame.

``points.py`` (a frame's points and the score of their pixel), ``grid.py`` (the rolling
grid: a ring buffer of weighted sums), ``truth.py`` (the grid's figures against a source's
ground truth on the ground), ``map.py`` (``TraversabilityMap``: what the session calls).
"""

from online_trav.mapping.grid import RollingGrid
from online_trav.mapping.map import TraversabilityMap
from online_trav.mapping.points import ScoredPoints, scored_points
from online_trav.mapping.truth import GridTruth, GroundTruthOnGround

__all__ = [
    "GridTruth",
    "GroundTruthOnGround",
    "RollingGrid",
    "ScoredPoints",
    "TraversabilityMap",
    "scored_points",
]
