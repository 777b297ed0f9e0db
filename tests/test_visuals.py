"""The fish as drawn: geometry, the URDF, the body mesh, TF and marker messages, and ucika-urdf (no ROS graph)."""

import subprocess
import sys
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from ucika_sim.physics.design import TABLE1, Design, FixedConstants
from ucika_sim.visual.fish_geometry import FishGeometry, fin_trailing_edge_xy, tail_point_xy, yaw_of_quaternion, yaw_quaternion
from ucika_sim.visual.sphere_mesh import read_stl_triangles, unit_sphere_stl, unit_sphere_triangles
from ucika_sim.visual.urdf import LinkNames, robot_urdf

from ros_helpers import INSTALL_DIR, REPO_ROOT

OTHER = Design.from_symbols(0.3, 2.0, 0.06, 0.09, 0.21, 0.33, 0.05)


def numbers(text):
    return [float(value) for value in text.split()]


def parse(urdf):
    """Links {name: element} and joints {name: element} of a URDF, with the checks a URDF parser makes."""
    robot = ET.fromstring(urdf)
    assert robot.tag == "robot" and robot.get("name")
    links = {link.get("name"): link for link in robot.findall("link")}
    joints = {joint.get("name"): joint for joint in robot.findall("joint")}
    materials = {material.get("name") for material in robot.findall("material")}
    children = [joint.find("child").get("link") for joint in joints.values()]
    parents = [joint.find("parent").get("link") for joint in joints.values()]
    assert len(set(children)) == len(children) and set(children) | set(parents) <= set(links)
    assert len(set(links) - set(children)) == 1  # one root: a tree
    for link in links.values():
        for visual in link.findall("visual"):
            assert visual.find("material").get("name") in materials
            assert len(visual.find("geometry")) == 1
    return links, joints


@pytest.mark.parametrize("design", [TABLE1, OTHER], ids=["table1", "other"])
def test_the_urdf_has_the_dimensions_of_the_design(design):
    constants = FixedConstants()
    geometry = FishGeometry.from_design(design, constants, peduncle_height_m=0.03)
    links, joints = parse(robot_urdf(geometry))
    assert set(links) == {"base_link", "tail_link", "fin_link"} and set(joints) == {"tail_joint", "fin_joint"}

    mesh = links["base_link"].find("visual/geometry/mesh")
    assert mesh.get("filename") == "package://ucika_sim/meshes/unit_sphere.stl"
    semi_axes = (constants.body_length_m / 2, design.body_horizontal_semi_axis_m, design.body_vertical_semi_axis_m)
    assert numbers(mesh.get("scale")) == pytest.approx(semi_axes)
    assert float(links["base_link"].find("inertial/mass").get("value")) == pytest.approx(design.body_mass_kg())
    assert float(links["tail_link"].find("inertial/mass").get("value")) == pytest.approx(design.tail_mass_kg())

    tail = joints["tail_joint"]
    assert tail.get("type") == "revolute" and numbers(tail.find("axis").get("xyz")) == [0, 0, 1]
    assert (tail.find("parent").get("link"), tail.find("child").get("link")) == ("base_link", "tail_link")
    assert numbers(tail.find("origin").get("xyz")) == pytest.approx([-constants.body_length_m / 2, 0, 0])
    assert float(tail.find("limit").get("lower")) < -design.amplitude_rad and float(tail.find("limit").get("upper")) > design.amplitude_rad

    peduncle = links["tail_link"].find("visual")
    assert numbers(peduncle.find("geometry/box").get("size")) == pytest.approx([design.peduncle_length_m, 0.012, 0.03])
    assert numbers(peduncle.find("origin").get("xyz")) == pytest.approx([-design.peduncle_length_m / 2, 0, 0])

    fin_joint = joints["fin_joint"]
    assert fin_joint.get("type") == "fixed" and fin_joint.find("parent").get("link") == "tail_link"
    assert numbers(fin_joint.find("origin").get("xyz")) == pytest.approx([-design.peduncle_length_m, 0, 0])
    fin = links["fin_link"].find("visual")
    chord, thickness, span = numbers(fin.find("geometry/box").get("size"))
    assert (chord, span) == pytest.approx((2 * design.fin_half_chord_m, design.fin_span_m)) and 0 < thickness < chord
    assert numbers(fin.find("origin").get("xyz")) == pytest.approx([-design.fin_half_chord_m, 0, 0])


def test_the_urdf_kinematics_put_point_2_where_the_model_does():
    """Chaining the URDF's joints with a tail angle gives eq. 2: x2 = x1 - l1/2 - l2 cos theta2, y2 = y1 - l2 sin theta2."""
    geometry = FishGeometry.from_design(OTHER)
    _, joints = parse(robot_urdf(geometry))
    tail_origin = np.array(numbers(joints["tail_joint"].find("origin").get("xyz")))
    fin_origin = np.array(numbers(joints["fin_joint"].find("origin").get("xyz")))
    x1, y1 = 0.7, -0.02
    for theta in np.linspace(-0.5, 0.5, 7):
        turn = np.array([[np.cos(theta), -np.sin(theta), 0], [np.sin(theta), np.cos(theta), 0], [0, 0, 1]])
        point2 = np.array([x1, y1, 0]) + tail_origin + turn @ fin_origin
        expected = (x1 - 0.26 / 2 - OTHER.peduncle_length_m * np.cos(theta), y1 - OTHER.peduncle_length_m * np.sin(theta))
        assert point2[:2] == pytest.approx(expected)
        assert tail_point_xy(geometry, x1, y1, theta, OTHER.peduncle_length_m) == pytest.approx(expected)


def test_names_of_the_links_and_joint_are_taken():
    links, joints = parse(robot_urdf(FishGeometry.from_design(TABLE1), LinkNames(base="body", tail_joint="caudal")))
    assert "body" in links and joints["caudal"].find("parent").get("link") == "body"


def test_the_shipped_mesh_is_a_closed_unit_sphere():
    data = (REPO_ROOT / "src/ucika_sim/meshes/unit_sphere.stl").read_bytes()
    assert data == unit_sphere_stl()  # the file is what the code makes
    assert (INSTALL_DIR / "ucika_sim/share/ucika_sim/meshes/unit_sphere.stl").read_bytes() == data
    triangles = read_stl_triangles(data)
    assert np.linalg.norm(triangles, axis=-1) == pytest.approx(1.0, abs=1e-6)
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    assert (np.einsum("ij,ij->i", normals, triangles.mean(axis=1)) > 0).all()  # wound outwards, none degenerate
    edges = {}
    for triangle in np.round(unit_sphere_triangles(), 9):
        for k in range(3):
            edge = (tuple(triangle[k]), tuple(triangle[(k + 1) % 3]))
            edges[edge] = edges.get(edge, 0) + 1
    assert all(edges.get((b, a)) == 1 for a, b in edges)  # every edge meets its twin: closed and consistently wound
    with pytest.raises(ValueError, match="84 bytes"):
        read_stl_triangles(data[:83])
    with pytest.raises(ValueError, match="triangles"):
        read_stl_triangles(data[:-1])


def test_quaternions_of_tail_angles_round_trip():
    theta = np.linspace(-1.5, 1.5, 11)
    quaternion = yaw_quaternion(theta)
    assert np.linalg.norm(quaternion, axis=-1) == pytest.approx(1.0)
    assert yaw_of_quaternion(quaternion) == pytest.approx(theta)


def test_tf_and_markers_follow_the_geometry():
    from ucika_sim.ros.conversions import seconds_to_time
    from ucika_sim.visual.markers import BODY_ID, FIN_ID, FORCE_ID, TRAIL_ID, MovingTransforms, fish_markers, static_transforms
    from visualization_msgs.msg import Marker

    geometry = FishGeometry.from_design(OTHER)
    frames = LinkNames()
    stamp = seconds_to_time(1.25)
    [fin] = static_transforms(geometry, frames).transforms
    assert (fin.header.frame_id, fin.child_frame_id, fin.transform.translation.x) == ("tail_link", "fin_link", -OTHER.peduncle_length_m)
    body, tail = MovingTransforms(geometry, frames).update(stamp, 0.4, 0.01, -0.2).transforms
    assert (body.header.frame_id, body.child_frame_id, tail.child_frame_id) == ("odom", "base_link", "tail_link")
    assert (body.transform.translation.x, body.transform.translation.y, tail.transform.translation.x) == (0.4, 0.01, -0.13)
    assert yaw_of_quaternion([0, 0, tail.transform.rotation.z, tail.transform.rotation.w]) == pytest.approx(-0.2)
    assert body.header.stamp == tail.header.stamp == stamp

    trail = fin_trailing_edge_xy(geometry, np.linspace(0, 0.1, 5), 0.0, np.linspace(-0.2, 0.2, 5))
    markers = {m.id: m for m in fish_markers(geometry, frames, stamp, -0.2, (0.1, -0.2), trail).markers}
    assert (markers[BODY_ID].scale.x, markers[BODY_ID].scale.y, markers[BODY_ID].scale.z) == pytest.approx((0.26, 0.18, 0.12))
    assert markers[FIN_ID].header.frame_id == "fin_link" and markers[FIN_ID].pose.position.x == pytest.approx(-0.05)
    arrow = markers[FORCE_ID]
    start, end = arrow.points
    assert (start.x, start.y) == pytest.approx(tuple(tail_point_xy(geometry, 0, 0, -0.2, OTHER.peduncle_length_m)))
    assert (end.x - start.x, end.y - start.y) == pytest.approx((0.1, -0.2))
    assert markers[TRAIL_ID].type == Marker.LINE_STRIP
    assert np.array([(p.x, p.y) for p in markers[TRAIL_ID].points]) == pytest.approx(trail)
    assert set(m.id for m in fish_markers(geometry, frames, stamp, 0.0).markers) == {0, 1, 2}  # no force, no trail


def test_ucika_urdf_writes_the_design_it_is_given(tmp_path):
    out = tmp_path / "fish.urdf"
    result = subprocess.run(["ucika-urdf", "--l2", "0.2", "--L", "0.3", "-o", str(out)], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    links, joints = parse(out.read_text())
    assert numbers(joints["fin_joint"].find("origin").get("xyz"))[0] == pytest.approx(-0.2)
    assert numbers(links["fin_link"].find("visual/geometry/box").get("size"))[2] == pytest.approx(0.3)
    default = subprocess.run(["ucika-urdf", "-o", "-"], capture_output=True, text=True, timeout=60)
    assert default.stdout == robot_urdf(FishGeometry.from_design(TABLE1))  # Table 1 by default

    bad = subprocess.run(["ucika-urdf", "--L", "0.1", "-o", str(tmp_path / "bad.urdf")], capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and len(bad.stderr.strip().splitlines()) == 1 and "fin_span_m" in bad.stderr
    assert not (tmp_path / "bad.urdf").exists()
    unwritable = subprocess.run(["ucika-urdf", "-o", str(tmp_path / "no" / "such" / "dir.urdf")], capture_output=True, text=True, timeout=60)
    assert unwritable.returncode == 1 and unwritable.stderr.startswith("ucika-urdf: error: cannot write")


def test_the_urdf_needs_no_ros():
    code = (
        "import sys, ucika_sim.visual.urdf, ucika_sim.visual.fish_geometry, ucika_sim.visual.sphere_mesh, ucika_sim.cli.urdf; "
        "assert not any(name.split('.')[0] in ('rclpy', 'tf2_msgs', 'visualization_msgs') for name in sys.modules), 'ROS imported'"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr


def test_markers_updated_in_place_follow_each_instant():
    from ucika_sim.ros.conversions import seconds_to_time
    from ucika_sim.visual.markers import FORCE_ID, TRAIL_ID, FishMarkers, trail_point

    geometry = FishGeometry.from_design(TABLE1)
    markers = FishMarkers(geometry, LinkNames(), force_at_mid_chord=True)
    first = markers.update(seconds_to_time(1.0), 0.1, (0.2, 0.0), [trail_point(0, 0), trail_point(0.1, 0.01)])
    assert {m.header.stamp.sec for m in first.markers} == {1} and len(first.markers) == 5
    second = markers.update(seconds_to_time(2.0), -0.1, (0.0, -0.3), [trail_point(0, 0), trail_point(0.1, 0.01), trail_point(0.2, 0.0)])
    parts = {m.id: m for m in second.markers}
    assert {m.header.stamp.sec for m in second.markers} == {2}
    start, end = parts[FORCE_ID].points
    # at mid-chord l2 + CC behind the tail joint, turned by -0.1 rad
    assert (start.x, start.y) == pytest.approx(tuple(tail_point_xy(geometry, 0, 0, -0.1, 0.14 + 0.07)))
    assert (end.x - start.x, end.y - start.y) == pytest.approx((0.0, -0.3))
    assert len(parts[TRAIL_ID].points) == 3
    assert {m.id for m in markers.update(seconds_to_time(3.0), 0.0).markers} == {0, 1, 2}


def test_markers_expire_a_while_after_the_last_message():
    """Before: lifetime 0 (for ever), so a stopped simulator's fish stayed drawn."""
    from ucika_sim.ros.conversions import seconds_to_time
    from ucika_sim.visual.markers import MARKER_LIFETIME_S, FishMarkers, fish_markers, trail_point

    geometry = FishGeometry.from_design(TABLE1)
    default = fish_markers(geometry, LinkNames(), seconds_to_time(1.0), 0.1, (0.2, 0.0), [[0, 0], [0.1, 0.01]])
    assert len(default.markers) == 5
    assert {(m.lifetime.sec, m.lifetime.nanosec) for m in default.markers} == {(int(MARKER_LIFETIME_S), 0)}
    slow = FishMarkers(geometry, LinkNames(), lifetime_s=2.5).update(seconds_to_time(1.0), 0.0, (0.1, 0.0), [trail_point(0, 0), trail_point(0.1, 0)])
    assert {(m.lifetime.sec, m.lifetime.nanosec) for m in slow.markers} == {(2, 500_000_000)}
