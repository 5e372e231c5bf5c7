"""The linkage as visualization_msgs/MarkerArray, for RViz and Foxglove (shared by the plant
and the markers node; not a node itself)."""

from __future__ import annotations

from typing import Any

from geometry_msgs.msg import Point
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from ..core import kinematics as kin
from ..interfaces.contract import FRAME as FRAME  # re-exported: the plant and markers use it


def linkage_markers(geom: kin.Geometry, q: Any, x: Any, stamp: Any) -> MarkerArray:
    """The linkage D-B-A-E-C (line strip), its joints (spheres) and the beam F-A."""
    header = Header(stamp=stamp, frame_id=FRAME)
    b, e = kin.elbows(geom, q)
    d, c = geom.bases
    f = geom.laser_mirror
    points = [Point(x=float(p[0]), y=float(p[1])) for p in (d, b, x, e, c)]

    def marker(i: int, kind: int, pts: list[Point], rgba: tuple[float, ...], size: float
               ) -> Marker:
        m = Marker(header=header, ns="pmech", id=i, type=kind, action=Marker.ADD, points=pts,
                   color=ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3]))
        m.scale.x = m.scale.y = m.scale.z = size
        m.pose.orientation.w = 1.0
        return m

    beam = [Point(x=float(f[0]), y=float(f[1])), Point(x=float(x[0]), y=float(x[1]))]
    return MarkerArray(markers=[marker(0, Marker.LINE_STRIP, points, (0.2, 0.4, 0.9, 1.0), 0.02),
                                marker(1, Marker.SPHERE_LIST, points, (0.9, 0.5, 0.1, 1.0), 0.04),
                                marker(2, Marker.LINE_LIST, beam, (1.0, 0.0, 0.0, 0.8), 0.005)])
