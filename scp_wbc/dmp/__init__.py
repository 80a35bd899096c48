"""Geometric-phase DMPs (Section III-B): AL-DMP, Geo-DMP and their synchronised pair."""

from scp_wbc.dmp.arc_length import ArcLengthDMP, PhasePath
from scp_wbc.dmp.geodesic import GeodesicQuaternionDMP, geodesic_length
from scp_wbc.dmp.pair import PoseDMP, PoseState, PoseTrajectory, next_segment, splice
from scp_wbc.dmp.phase import DMPConfig, DMPError
from scp_wbc.dmp.profile import PathSpeedProfile

__all__ = [
    "ArcLengthDMP", "DMPConfig", "DMPError", "GeodesicQuaternionDMP", "PathSpeedProfile", "PhasePath",
    "PoseDMP", "PoseState", "PoseTrajectory", "geodesic_length", "next_segment", "splice",
]
