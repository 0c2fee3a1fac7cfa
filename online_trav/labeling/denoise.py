"""Unsupervised removal of airborne LiDAR returns (dust, rain, snow) before occlusion tests.

Dynamic-radius outlier removal (Charron et al., 2018): a return is kept when it has at least
``min_neighbours`` other returns within a radius that grows with its range, since the
spacing of returns from real surfaces grows with range while airborne returns stay isolated.
Without it, a snowflake in front of a contact point would mark that point occluded.
"""

from __future__ import annotations

import numpy as np

from online_trav._open3d import import_open3d
from online_trav.config import DenoiseConfig


def dror_keep(xyz: np.ndarray, config: DenoiseConfig) -> np.ndarray:
    """Boolean mask (N,) of the returns in ``xyz`` (N x 3) that are not airborne noise."""
    n = len(xyz)
    k = config.min_neighbours + 1  # the nearest neighbour of a return is itself
    if n < k:
        return np.zeros(n, dtype=bool)
    o3d = import_open3d()
    points = o3d.core.Tensor(np.ascontiguousarray(xyz[:, :3], dtype=np.float32))
    search = o3d.core.nns.NearestNeighborSearch(points)
    search.knn_index()
    _, sq_dist = search.knn_search(points, k)
    kth = sq_dist.numpy()[:, -1]
    rho = np.linalg.norm(xyz[:, :3], axis=1)
    radius = np.maximum(config.radius_min_m, config.radius_per_m * rho)
    return kth <= radius**2
