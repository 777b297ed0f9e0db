"""The unit sphere as a binary STL mesh: URDF has no ellipsoid, but a mesh takes a scale.

``meshes/unit_sphere.stl`` (installed to ``share/ucika_sim/meshes``) is
:func:`unit_sphere_stl` with the defaults; the URDF scales it by the body's
semi-axes. Written here because the format is 50 bytes a triangle and a mesh
library would be a dependency for one file. Plain numpy, no ROS.
"""

from __future__ import annotations

import numpy as np

STL_TRIANGLE = np.dtype([("normal", "<f4", 3), ("vertices", "<f4", (3, 3)), ("attribute", "<u2")])
STL_HEADER = b"UC-Ika sim: unit sphere (scaled to the body ellipsoid by the URDF)".ljust(80, b" ")


def unit_sphere_triangles(rings: int = 12, segments: int = 24) -> np.ndarray:
    """Triangles of a UV sphere of radius 1, wound counter-clockwise seen from outside; shape (n, 3, 3)."""
    if rings < 2 or segments < 3:
        raise ValueError(f"a sphere needs rings >= 2 and segments >= 3, not {rings}, {segments}")
    polar = np.linspace(0.0, np.pi, rings + 1)[:, None]
    azimuth = np.linspace(0.0, 2 * np.pi, segments + 1)[None, :]
    grid = np.stack(np.broadcast_arrays(np.sin(polar) * np.cos(azimuth), np.sin(polar) * np.sin(azimuth), np.cos(polar)), axis=-1)
    top_left, top_right = grid[:-1, :-1], grid[:-1, 1:]
    bottom_left, bottom_right = grid[1:, :-1], grid[1:, 1:]
    # Each band of quads is two triangles; at the poles one of them is degenerate and dropped.
    upper = np.stack([top_left, bottom_left, bottom_right], axis=-2)[:-1].reshape(-1, 3, 3)
    lower = np.stack([top_left, bottom_right, top_right], axis=-2)[1:].reshape(-1, 3, 3)
    return np.concatenate([upper, lower])


def stl_bytes(triangles: np.ndarray) -> bytes:
    """Binary STL of triangles of shape (n, 3, 3), each with its outward unit normal."""
    triangles = np.asarray(triangles, dtype=float)
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    records = np.zeros(len(triangles), dtype=STL_TRIANGLE)
    records["normal"] = normals
    records["vertices"] = triangles
    return STL_HEADER + np.uint32(len(records)).tobytes() + records.tobytes()


def read_stl_triangles(data: bytes) -> np.ndarray:
    """Triangles (n, 3, 3) of a binary STL; ValueError if its length does not match its count."""
    if len(data) < 84:
        raise ValueError(f"a binary STL has at least 84 bytes, this one {len(data)}")
    count = int(np.frombuffer(data, dtype="<u4", count=1, offset=80)[0])
    if len(data) != 84 + count * STL_TRIANGLE.itemsize:
        raise ValueError(f"a binary STL of {count} triangles has {84 + count * STL_TRIANGLE.itemsize} bytes, this one {len(data)}")
    return np.frombuffer(data, dtype=STL_TRIANGLE, offset=84)["vertices"].astype(float)


def unit_sphere_stl(rings: int = 12, segments: int = 24) -> bytes:
    return stl_bytes(unit_sphere_triangles(rings, segments))
