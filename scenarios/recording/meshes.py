"""The Panda's visual meshes for the recording: COLLADA (.dae) files read into indexed triangle
meshes with their colours, welded on a grid of ``MESH_CELL`` (m), and posed on their links.

Rerun's Asset3D reads glTF/GLB, OBJ, STL and PLY, not COLLADA, so the visual meshes of
example-robot-data are read here (triangles only) and logged as Mesh3D (:mod:`.lab`).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from functools import cache
from pathlib import Path

import numpy as np

from controllers.errors import ConfigurationError

MESH_CELL = 0.005  # m: vertex clustering of the visual meshes (keeps a recording small)


@dataclass(frozen=True, eq=False)
class TriangleMesh:
    """An indexed triangle mesh: vertices (m, 3) m, triangles (t, 3), smooth normals (m, 3)
    and one colour per vertex (m, 3) uint8."""

    vertices: np.ndarray
    triangles: np.ndarray
    normals: np.ndarray
    colours: np.ndarray


@dataclass(frozen=True, eq=False)
class MeshPart:
    """One visual part of the robot rigidly attached to ``link`` at ``T_link_part``: a mesh,
    or a box of ``half_size`` (m) and ``colour``."""

    entity: str
    link: str
    T_link_part: np.ndarray
    mesh: TriangleMesh | None = None
    half_size: tuple[float, float, float] | None = None
    colour: tuple[int, int, int] = (60, 60, 60)


_NS = {"c": "http://www.collada.org/2005/11/COLLADASchema"}


def _floats(el) -> np.ndarray:
    """The numbers of an XML element's text."""
    return np.array(el.text.split(), dtype=float)


def _dae_colours(root) -> dict[str, np.ndarray]:
    """material id → diffuse RGBA (0…1) of a COLLADA file."""
    effects = {}
    for eff in root.iterfind(".//c:library_effects/c:effect", _NS):
        col = eff.find(".//c:diffuse/c:color", _NS)
        effects[eff.get("id")] = None if col is None else _floats(col)
    out = {}
    for mat in root.iterfind(".//c:library_materials/c:material", _NS):
        ie = mat.find("c:instance_effect", _NS)
        out[mat.get("id")] = None if ie is None else effects.get(ie.get("url", "").lstrip("#"))
    return out


@cache
def load_collada(path: Path, cell: float = MESH_CELL) -> TriangleMesh:
    """The triangles of a COLLADA (.dae) file in m, with its node transforms and diffuse colours,
    vertices of one ``cell`` (m) merged (the recording stays small; the shape moves < cell)."""
    root = ET.parse(path).getroot()
    colours = _dae_colours(root)
    geoms = {g.get("id"): g for g in root.iterfind(".//c:library_geometries/c:geometry", _NS)}
    P, tris, C, n0 = [], [], [], 0
    for node in root.iterfind(".//c:visual_scene//c:node", _NS):
        m = node.find("c:matrix", _NS)
        M = np.eye(4) if m is None else _floats(m).reshape(4, 4)
        for ig in node.iterfind("c:instance_geometry", _NS):
            bind = {
                im.get("symbol"): im.get("target", "").lstrip("#")
                for im in ig.iterfind(".//c:instance_material", _NS)
            }
            mesh = geoms[ig.get("url").lstrip("#")].find("c:mesh", _NS)
            src = {
                s.get("id"): s.find("c:float_array", _NS) for s in mesh.iterfind("c:source", _NS)
            }
            pos_id = mesh.find("c:vertices/c:input[@semantic='POSITION']", _NS).get("source")
            pos = _floats(src[pos_id.lstrip("#")]).reshape(-1, 3) @ M[:3, :3].T + M[:3, 3]
            for tri in mesh.iterfind("c:triangles", _NS):
                inputs = tri.findall("c:input", _NS)
                stride = max(int(i.get("offset", 0)) for i in inputs) + 1
                voff = next(
                    int(i.get("offset", 0)) for i in inputs if i.get("semantic") == "VERTEX"
                )
                idx = _floats(tri.find("c:p", _NS)).astype(int).reshape(-1, stride)[:, voff]
                used, inv = np.unique(idx, return_inverse=True)
                rgba = colours.get(bind.get(tri.get("material"), tri.get("material")))
                rgba = np.array([0.8, 0.8, 0.8, 1.0]) if rgba is None else rgba
                P.append(pos[used])
                tris.append(inv.reshape(-1, 3) + n0)
                C.append(np.tile(np.round(255 * np.clip(rgba[:3], 0, 1)), (len(used), 1)))
                n0 += len(used)
    if not P:
        raise ConfigurationError(f"{path}: no triangles in this COLLADA file")
    return _weld(np.vstack(P), np.vstack(tris), np.vstack(C).astype(np.uint8), cell)


def _weld(P: np.ndarray, T: np.ndarray, C: np.ndarray, cell: float) -> TriangleMesh:
    """Merge the vertices of one grid cell (mean position), drop degenerate and repeated
    triangles, and compute area-weighted vertex normals."""
    key = np.floor(P / cell).astype(np.int64)
    _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    inv = inv.ravel()
    V = np.zeros((len(first), 3))
    np.add.at(V, inv, P)
    V /= np.bincount(inv, minlength=len(first))[:, None]
    J = inv[T]
    J = J[(J[:, 0] != J[:, 1]) & (J[:, 1] != J[:, 2]) & (J[:, 0] != J[:, 2])]
    _, keep = np.unique(np.sort(J, axis=1), axis=0, return_index=True)
    J = J[np.sort(keep)]
    used, J = np.unique(J, return_inverse=True)  # drop the vertices no triangle uses
    V, J, colours = V[used], J.reshape(-1, 3), C[first][used]
    face = np.cross(V[J[:, 1]] - V[J[:, 0]], V[J[:, 2]] - V[J[:, 0]])
    N = np.zeros_like(V)
    for c in range(3):
        np.add.at(N, J[:, c], face)
    norm = np.linalg.norm(N, axis=1, keepdims=True)
    N = N / np.where(norm > 0, norm, 1.0)
    return TriangleMesh(V.astype(np.float32), J.astype(np.uint32), N.astype(np.float32), colours)


def robot_mesh_parts(urdf_path: Path, package_dir: Path) -> tuple[MeshPart, ...]:
    """The URDF's visual meshes, each with its pose on its link as Pinocchio computes it:
    T_link_part = oMf[link]⁻¹ · oMg (``updateGeometryPlacements``; a geometry placement is
    relative to the parent *joint*, so composing it with the link frame would apply the
    link8 → hand offset twice). Same at every q: the part is rigid on its link."""
    import pinocchio as pin

    model = pin.buildModelFromUrdf(str(urdf_path))
    geom = pin.buildGeomFromUrdf(
        model, str(urdf_path), pin.GeometryType.VISUAL, package_dirs=[str(package_dir)]
    )
    data, gdata = model.createData(), pin.GeometryData(geom)
    q = pin.neutral(model)
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    pin.updateGeometryPlacements(model, data, geom, gdata)
    parts = []
    for i, obj in enumerate(geom.geometryObjects):
        link = model.frames[obj.parentFrame].name
        T = np.asarray((data.oMf[obj.parentFrame].inverse() * gdata.oMg[i]).homogeneous)
        if obj.meshPath and obj.meshPath.lower().endswith(".dae"):
            mesh = load_collada(Path(obj.meshPath))
            parts.append(MeshPart(f"{link}/{obj.name}", link, T, mesh=mesh))
    return tuple(parts)
