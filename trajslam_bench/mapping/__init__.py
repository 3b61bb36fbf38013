"""Occupancy-grid mapping from LIDAR scans at estimated poses (thesis 4.2.4)."""

from trajslam_bench.mapping.occupancy_grid import (
    FREE,
    OCCUPIED,
    UNKNOWN,
    OccupancyGridMapper,
    downsample_keep_walls,
    to_float_view,
)
from trajslam_bench.mapping.quality import explored_share, map_quality

__all__ = [
    "FREE",
    "OCCUPIED",
    "UNKNOWN",
    "OccupancyGridMapper",
    "to_float_view",
    "downsample_keep_walls",
    "map_quality",
    "explored_share",
]
