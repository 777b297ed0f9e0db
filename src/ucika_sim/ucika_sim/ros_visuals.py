"""TF and marker messages of the fish: what RViz and Foxglove draw it from.

``/tf``: ``odom -> base_link`` (the body's position; it does not rotate) and
``base_link -> tail_link`` (the tail joint, turned by theta2 about Z);
``/tf_static``: ``tail_link -> fin_link``. Markers (visualization_msgs): the
body ellipsoid, the peduncle and the fin in the frames of that tree, the fin
force as an arrow and the trail of the fin's trailing edge in ``odom``.

Part of the ROS shell: imports generated message classes, never rclpy.
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, TransformStamped
from std_msgs.msg import ColorRGBA
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

from .fish_geometry import FishGeometry, fin_force_origin_xy, yaw_quaternion
from .urdf import LinkNames

MARKER_NAMESPACE = "ucika"
#: Marker ids, one per part.
BODY_ID, PEDUNCLE_ID, FIN_ID, FORCE_ID, TRAIL_ID = range(5)
#: Drawn length of the fin force arrow per newton [m/N]: Table 1's peak fin force (about 0.3 N) is a 0.3 m arrow.
FORCE_ARROW_M_PER_N = 1.0
TRAIL_WIDTH_M = 0.003


def _transform(stamp: Time, parent: str, child: str, xyz, quaternion=(0.0, 0.0, 0.0, 1.0)) -> TransformStamped:
    transform = TransformStamped(child_frame_id=child)
    transform.header.stamp, transform.header.frame_id = stamp, parent
    transform.transform.translation.x, transform.transform.translation.y, transform.transform.translation.z = (float(v) for v in xyz)
    rotation = transform.transform.rotation
    rotation.x, rotation.y, rotation.z, rotation.w = (float(v) for v in quaternion)
    return transform


def static_transforms(geometry: FishGeometry, frames: LinkNames, stamp: Time = Time()) -> TFMessage:
    """``/tf_static``: the fin fixed at the end of the peduncle."""
    return TFMessage(transforms=[_transform(stamp, frames.tail, frames.fin, geometry.fin_joint_xyz)])


class MovingTransforms:
    """``/tf`` messages of one fish, built once and updated in place (a tick publishes one)."""

    def __init__(self, geometry: FishGeometry, frames: LinkNames):
        self.message = TFMessage(
            transforms=[
                _transform(Time(), frames.odom, frames.base, (0.0, 0.0, 0.0)),
                _transform(Time(), frames.base, frames.tail, geometry.tail_joint_xyz),
            ]
        )

    def update(self, stamp: Time, x_m: float, y_m: float, tail_angle_rad: float) -> TFMessage:
        body, tail = self.message.transforms
        body.header.stamp = tail.header.stamp = stamp
        body.transform.translation.x, body.transform.translation.y = float(x_m), float(y_m)
        _, _, tail.transform.rotation.z, tail.transform.rotation.w = (float(v) for v in yaw_quaternion(tail_angle_rad))
        return self.message


def _marker(stamp: Time, frame: str, marker_id: int, marker_type: int, scale, rgba, xyz=(0.0, 0.0, 0.0)) -> Marker:
    marker = Marker(ns=MARKER_NAMESPACE, id=marker_id, type=marker_type, action=Marker.ADD, lifetime=Duration())
    marker.header.stamp, marker.header.frame_id = stamp, frame
    marker.pose.position.x, marker.pose.position.y, marker.pose.position.z = (float(v) for v in xyz)
    marker.pose.orientation.w = 1.0
    marker.scale.x, marker.scale.y, marker.scale.z = (float(v) for v in scale)
    marker.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
    return marker


def fish_markers(
    geometry: FishGeometry,
    frames: LinkNames,
    stamp: Time,
    tail_angle_rad: float,
    fin_force_xy_n=None,
    trail_xy_m=None,
    force_at_mid_chord: bool = False,
) -> MarkerArray:
    """The fish as markers at one instant.

    ``fin_force_xy_n``: the fin force on the body in ``base_link`` [N] (an
    arrow from where it acts), or None; ``trail_xy_m``: the fin tip's recent
    positions in ``odom``, shape (n, 2) [m], or None.
    """
    body = _marker(stamp, frames.base, BODY_ID, Marker.SPHERE, [2 * s for s in geometry.body_semi_axes_m], (0.95, 0.55, 0.15, 1.0))
    peduncle = _marker(
        stamp, frames.tail, PEDUNCLE_ID, Marker.CUBE, geometry.peduncle_size_xyz, (0.3, 0.3, 0.35, 1.0), (-geometry.peduncle_length_m / 2, 0, 0)
    )
    fin = _marker(stamp, frames.fin, FIN_ID, Marker.CUBE, geometry.fin_size_xyz, (0.2, 0.5, 0.9, 0.85), geometry.fin_centre_xyz)
    for part in (body, peduncle, fin):
        part.frame_locked = True  # they move with their frames between marker messages
    markers = [body, peduncle, fin]
    if fin_force_xy_n is not None:
        start = fin_force_origin_xy(geometry, tail_angle_rad, force_at_mid_chord)
        end = start + FORCE_ARROW_M_PER_N * np.asarray(fin_force_xy_n, dtype=float)
        arrow = _marker(stamp, frames.base, FORCE_ID, Marker.ARROW, (0.006, 0.012, 0.015), (0.9, 0.1, 0.1, 1.0))
        arrow.points = [Point(x=float(start[0]), y=float(start[1])), Point(x=float(end[0]), y=float(end[1]))]
        markers.append(arrow)
    if trail_xy_m is not None and len(trail_xy_m) >= 2:
        trail = _marker(stamp, frames.odom, TRAIL_ID, Marker.LINE_STRIP, (TRAIL_WIDTH_M, 0.0, 0.0), (0.2, 0.8, 0.9, 0.8))
        trail.points = [Point(x=float(x), y=float(y)) for x, y in np.asarray(trail_xy_m, dtype=float)]
        markers.append(trail)
    return MarkerArray(markers=markers)
