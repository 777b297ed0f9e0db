"""TF and marker messages of the fish: what RViz and Foxglove draw it from.

``/tf``: ``odom -> base_link`` (the body's position; it does not rotate) and
``base_link -> tail_link`` (the tail joint, turned by theta2 about Z);
``/tf_static``: ``tail_link -> fin_link``. Markers (visualization_msgs): the
body ellipsoid, the peduncle and the fin in the frames of that tree, the fin
force as an arrow and the trail of the fin's trailing edge in ``odom``.

Part of the ROS shell: imports generated message classes, never rclpy.
"""

from __future__ import annotations

import math

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Point, TransformStamped
from std_msgs.msg import ColorRGBA
from tf2_msgs.msg import TFMessage
from visualization_msgs.msg import Marker, MarkerArray

from .fish_geometry import FishGeometry, fin_force_origin_xy
from .urdf import LinkNames

MARKER_NAMESPACE = "ucika"
#: How long a drawn fish stays after its last marker message [s]: a stopped simulator's fish fades
#: instead of staying drawn for ever (RViz's default, lifetime 0); markers come at several Hz.
MARKER_LIFETIME_S = 1.0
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

    def update(self, stamp: Time, x_m: float, y_m: float, tail_angle_rad: float, heading_rad: float = 0.0) -> TFMessage:
        """The transforms at ``stamp`` (``heading_rad``: the body's yaw psi, the planar model's)."""
        body, tail = self.message.transforms
        body.header.stamp = tail.header.stamp = stamp
        body.transform.translation.x, body.transform.translation.y = float(x_m), float(y_m)
        # A scalar per tick: math, not numpy's yaw_quaternion, which costs more than the rest of the update.
        half = 0.5 * float(heading_rad)
        body.transform.rotation.z, body.transform.rotation.w = math.sin(half), math.cos(half)
        half = 0.5 * float(tail_angle_rad)
        tail.transform.rotation.z, tail.transform.rotation.w = math.sin(half), math.cos(half)
        return self.message


def _marker(frame: str, marker_id: int, marker_type: int, scale, rgba, xyz=(0.0, 0.0, 0.0), lifetime_s: float = MARKER_LIFETIME_S) -> Marker:
    seconds, nanoseconds = divmod(int(round(lifetime_s * 1e9)), 1_000_000_000)
    marker = Marker(ns=MARKER_NAMESPACE, id=marker_id, type=marker_type, action=Marker.ADD, lifetime=Duration(sec=seconds, nanosec=nanoseconds))
    marker.header.frame_id = frame
    marker.pose.position.x, marker.pose.position.y, marker.pose.position.z = (float(v) for v in xyz)
    marker.pose.orientation.w = 1.0
    marker.scale.x, marker.scale.y, marker.scale.z = (float(v) for v in scale)
    marker.color = ColorRGBA(r=rgba[0], g=rgba[1], b=rgba[2], a=rgba[3])
    return marker


def trail_point(x_m: float, y_m: float) -> Point:
    """A point of the fin tip's trail in ``odom`` (made once per sample: building Points is what markers cost)."""
    return Point(x=float(x_m), y=float(y_m))


class FishMarkers:
    """The fish as markers, built once per geometry and updated in place.

    Body, peduncle and fin are fixed in their frames (``frame_locked``: they
    move with the TF tree between marker messages); the fin force arrow and
    the fin tip's trail change with every message.
    """

    def __init__(self, geometry: FishGeometry, frames: LinkNames, force_at_mid_chord: bool = False,
                 lifetime_s: float = MARKER_LIFETIME_S):
        """``lifetime_s``: how long each message's markers stay drawn without a newer one [s]."""
        self.geometry = geometry
        self.force_at_mid_chord = force_at_mid_chord
        life = {"lifetime_s": lifetime_s}
        body = _marker(frames.base, BODY_ID, Marker.SPHERE, [2 * s for s in geometry.body_semi_axes_m], (0.95, 0.55, 0.15, 1.0), **life)
        peduncle = _marker(
            frames.tail, PEDUNCLE_ID, Marker.CUBE, geometry.peduncle_size_xyz, (0.3, 0.3, 0.35, 1.0), (-geometry.peduncle_length_m / 2, 0, 0), **life
        )
        fin = _marker(frames.fin, FIN_ID, Marker.CUBE, geometry.fin_size_xyz, (0.2, 0.5, 0.9, 0.85), geometry.fin_centre_xyz, **life)
        for part in (body, peduncle, fin):
            part.frame_locked = True
        self.parts = [body, peduncle, fin]
        self.arrow = _marker(frames.base, FORCE_ID, Marker.ARROW, (0.006, 0.012, 0.015), (0.9, 0.1, 0.1, 1.0), **life)
        self.arrow.points = [Point(), Point()]
        self.trail = _marker(frames.odom, TRAIL_ID, Marker.LINE_STRIP, (TRAIL_WIDTH_M, 0.0, 0.0), (0.2, 0.8, 0.9, 0.8), **life)
        self.message = MarkerArray()

    def update(self, stamp: Time, tail_angle_rad: float, fin_force_xy_n=None, trail_points=None) -> MarkerArray:
        """The markers at ``stamp``: ``fin_force_xy_n`` the fin force on the body in ``base_link`` [N] (an arrow
        from where it acts) or None; ``trail_points`` the fin tip's recent positions (:func:`trail_point`) or None."""
        markers = list(self.parts)
        if fin_force_xy_n is not None:
            start = fin_force_origin_xy(self.geometry, tail_angle_rad, self.force_at_mid_chord)
            tail, head = self.arrow.points
            tail.x, tail.y = float(start[0]), float(start[1])
            head.x = tail.x + FORCE_ARROW_M_PER_N * float(fin_force_xy_n[0])
            head.y = tail.y + FORCE_ARROW_M_PER_N * float(fin_force_xy_n[1])
            markers.append(self.arrow)
        if trail_points is not None and len(trail_points) >= 2:
            self.trail.points = list(trail_points)
            markers.append(self.trail)
        for marker in markers:
            marker.header.stamp = stamp
        self.message.markers = markers
        return self.message


def fish_markers(
    geometry: FishGeometry,
    frames: LinkNames,
    stamp: Time,
    tail_angle_rad: float,
    fin_force_xy_n=None,
    trail_xy_m=None,
    force_at_mid_chord: bool = False,
) -> MarkerArray:
    """The fish as markers at one instant, a new message (``trail_xy_m``: shape (n, 2) [m] in ``odom``, or None)."""
    points = None if trail_xy_m is None else [trail_point(x, y) for x, y in np.asarray(trail_xy_m, dtype=float)]
    return FishMarkers(geometry, frames, force_at_mid_chord).update(stamp, tail_angle_rad, fin_force_xy_n, points)
