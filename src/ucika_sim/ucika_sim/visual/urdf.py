"""The URDF of a design: what ``robot_description`` carries and ``ucika-urdf`` writes.

Three links and two joints (frames as in :mod:`ucika_sim.visual.fish_geometry`):

- ``base_link``: the ellipsoid body, semi-axes l1/2 (X), b (Y), a (Z), drawn as
  the unit sphere mesh scaled by them (URDF has no ellipsoid), mass m1;
- ``tail_joint`` (revolute about Z, at x = -l1/2) to ``tail_link``: the
  peduncle, a bar of length l2 behind the joint, mass m2;
- ``fin_joint`` (fixed, at x = -l2 in ``tail_link``) to ``fin_link``: the fin
  plate, chord 2 CC along the peduncle behind point 2, span L vertical.

Plain Python (xml.etree), no ROS.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
from dataclasses import dataclass

from .fish_geometry import FishGeometry

#: Where the installed mesh is found on a ROS install (share/ucika_sim/meshes).
BODY_MESH_URI = "package://ucika_sim/meshes/unit_sphere.stl"
#: Tail joint limits of the URDF: the simulator's default max_tail_angle_rad, and generous rate and torque.
TAIL_JOINT_LIMIT_RAD = math.pi / 2
TAIL_JOINT_VELOCITY_RAD_S = 20.0
TAIL_JOINT_EFFORT_NM = 10.0


@dataclass(frozen=True)
class LinkNames:
    """Frame and joint names of the fish; ``odom``, the world frame of its TF tree, is not in the URDF."""

    odom: str = "odom"
    base: str = "base_link"
    tail: str = "tail_link"
    fin: str = "fin_link"
    tail_joint: str = "tail_joint"
    fin_joint: str = "fin_joint"


def _numbers(values) -> str:
    return " ".join(f"{float(value):.9g}" for value in values)


def _origin(parent: ET.Element, xyz=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> None:
    ET.SubElement(parent, "origin", xyz=_numbers(xyz), rpy=_numbers(rpy))


def _inertial(link: ET.Element, mass_kg: float, centre_xyz, diagonal) -> None:
    inertial = ET.SubElement(link, "inertial")
    _origin(inertial, centre_xyz)
    ET.SubElement(inertial, "mass", value=f"{mass_kg:.9g}")
    ixx, iyy, izz = diagonal
    ET.SubElement(inertial, "inertia", ixx=f"{ixx:.9g}", ixy="0", ixz="0", iyy=f"{iyy:.9g}", iyz="0", izz=f"{izz:.9g}")


def _visual(link: ET.Element, name: str, material: str, centre_xyz, geometry_tag: str, **attributes) -> None:
    visual = ET.SubElement(link, "visual", name=name)
    _origin(visual, centre_xyz)
    ET.SubElement(ET.SubElement(visual, "geometry"), geometry_tag, **attributes)
    ET.SubElement(visual, "material", name=material)


def _box_inertia(mass_kg: float, size) -> tuple:
    x, y, z = size
    return (mass_kg * (y * y + z * z) / 12, mass_kg * (x * x + z * z) / 12, mass_kg * (x * x + y * y) / 12)


def robot_urdf(geometry: FishGeometry, names: LinkNames = LinkNames(), body_mesh_uri: str = BODY_MESH_URI) -> str:
    """The URDF (XML text) of the fish of ``geometry``."""
    robot = ET.Element("robot", name="ucika")
    for material, rgba in (("body", "0.95 0.55 0.15 1"), ("tail", "0.3 0.3 0.35 1"), ("fin", "0.2 0.5 0.9 0.85")):
        ET.SubElement(ET.SubElement(robot, "material", name=material), "color", rgba=rgba)

    semi_x, semi_y, semi_z = geometry.body_semi_axes_m
    base = ET.SubElement(robot, "link", name=names.base)
    _visual(base, "body", "body", (0, 0, 0), "mesh", filename=body_mesh_uri, scale=_numbers(geometry.body_semi_axes_m))
    m1 = geometry.body_mass_kg
    _inertial(base, m1, (0, 0, 0), (m1 * (semi_y**2 + semi_z**2) / 5, m1 * (semi_x**2 + semi_z**2) / 5, m1 * (semi_x**2 + semi_y**2) / 5))

    tail = ET.SubElement(robot, "link", name=names.tail)
    peduncle_centre = (-geometry.peduncle_length_m / 2, 0.0, 0.0)
    _visual(tail, "peduncle", "tail", peduncle_centre, "box", size=_numbers(geometry.peduncle_size_xyz))
    _inertial(tail, geometry.tail_mass_kg, peduncle_centre, _box_inertia(geometry.tail_mass_kg, geometry.peduncle_size_xyz))

    fin = ET.SubElement(robot, "link", name=names.fin)
    _visual(fin, "fin", "fin", geometry.fin_centre_xyz, "box", size=_numbers(geometry.fin_size_xyz))

    joint = ET.SubElement(robot, "joint", name=names.tail_joint, type="revolute")
    ET.SubElement(joint, "parent", link=names.base)
    ET.SubElement(joint, "child", link=names.tail)
    _origin(joint, geometry.tail_joint_xyz)
    ET.SubElement(joint, "axis", xyz="0 0 1")
    ET.SubElement(
        joint,
        "limit",
        lower=f"{-TAIL_JOINT_LIMIT_RAD:.9g}",
        upper=f"{TAIL_JOINT_LIMIT_RAD:.9g}",
        velocity=f"{TAIL_JOINT_VELOCITY_RAD_S:g}",
        effort=f"{TAIL_JOINT_EFFORT_NM:g}",
    )
    fixed = ET.SubElement(robot, "joint", name=names.fin_joint, type="fixed")
    ET.SubElement(fixed, "parent", link=names.tail)
    ET.SubElement(fixed, "child", link=names.fin)
    _origin(fixed, geometry.fin_joint_xyz)

    ET.indent(robot)
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"
