"""Labelled triangle meshes: the :class:`TriMesh` container, primitives and area-uniform sampling.

Every face carries a part label (0 wood, 1 leaf, 2 ground, 3 other — the :class:`~sapling_jax.io.Cloud`
convention), an instance id (sapling index + 1, 0 for the rest of the plot) and an albedo.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

WOOD, LEAF, GROUND, OTHER = 0, 1, 2, 3


@dataclass
class TriMesh:
    """Vertices (V, 3) float64, triangles (F, 3) int64, per-face labels, instance ids and albedo (F, 3)."""

    vertices: np.ndarray
    triangles: np.ndarray
    labels: np.ndarray
    instance: np.ndarray
    albedo: np.ndarray

    def __post_init__(self) -> None:
        self.vertices = np.asarray(self.vertices, np.float64).reshape(-1, 3)
        self.triangles = np.asarray(self.triangles, np.int64).reshape(-1, 3)
        f = len(self.triangles)
        self.labels = np.broadcast_to(np.asarray(self.labels, np.int32), (f,)).copy()
        self.instance = np.broadcast_to(np.asarray(self.instance, np.int32), (f,)).copy()
        self.albedo = np.broadcast_to(np.asarray(self.albedo, np.float32), (f, 3)).copy()

    def __len__(self) -> int:
        return len(self.triangles)

    def face_areas(self) -> np.ndarray:
        a, b, c = (self.vertices[self.triangles[:, k]] for k in range(3))
        return 0.5 * np.linalg.norm(np.cross(b - a, c - a), axis=1)

    def transformed(self, T: np.ndarray) -> TriMesh:
        T = np.asarray(T, np.float64)
        return TriMesh(
            self.vertices @ T[:3, :3].T + T[:3, 3], self.triangles, self.labels, self.instance, self.albedo
        )

    def select_faces(self, mask: np.ndarray) -> TriMesh:
        return TriMesh(
            self.vertices, self.triangles[mask], self.labels[mask], self.instance[mask], self.albedo[mask]
        )


def empty_mesh() -> TriMesh:
    return TriMesh(np.zeros((0, 3)), np.zeros((0, 3), np.int64), 0, 0, 0.0)


def concat(meshes: list[TriMesh]) -> TriMesh:
    """One mesh holding all faces of ``meshes`` (vertex indices offset)."""
    meshes = [m for m in meshes if len(m)]
    if not meshes:
        return empty_mesh()
    offsets = np.cumsum([0] + [len(m.vertices) for m in meshes[:-1]])
    return TriMesh(
        np.concatenate([m.vertices for m in meshes]),
        np.concatenate([m.triangles + o for m, o in zip(meshes, offsets)]),
        np.concatenate([m.labels for m in meshes]),
        np.concatenate([m.instance for m in meshes]),
        np.concatenate([m.albedo for m in meshes]),
    )


def perpendicular_frames(d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors ``u, v`` completing each unit direction ``d`` (..., 3) to a right-handed frame."""
    d = d / np.linalg.norm(d, axis=-1, keepdims=True)
    helper = np.where(np.abs(d[..., 2:3]) < 0.9, [0.0, 0.0, 1.0], [1.0, 0.0, 0.0])
    u = np.cross(d, helper)
    u /= np.linalg.norm(u, axis=-1, keepdims=True)
    return u, np.cross(d, u)


def frusta(
    a: np.ndarray, b: np.ndarray, ra: np.ndarray, rb: np.ndarray, sides: int
) -> tuple[np.ndarray, np.ndarray]:
    """Open truncated cones from ``a`` (E, 3) radius ``ra`` to ``b`` radius ``rb``: (vertices, triangles).

    Each cone has ``2·sides`` vertices and ``2·sides`` triangles with outward winding.
    """
    e = len(a)
    u, v = perpendicular_frames(b - a)
    ang = 2.0 * np.pi * np.arange(sides) / sides
    ring = np.cos(ang)[None, :, None] * u[:, None] + np.sin(ang)[None, :, None] * v[:, None]  # (E, S, 3)
    va = a[:, None] + ra[:, None, None] * ring
    vb = b[:, None] + rb[:, None, None] * ring
    verts = np.concatenate([va, vb], axis=1).reshape(-1, 3)
    k = np.arange(sides)
    k1 = (k + 1) % sides
    quad = np.stack([np.stack([k, k1, sides + k1], 1), np.stack([k, sides + k1, sides + k], 1)], 1).reshape(
        -1, 3
    )
    tris = (quad[None] + (2 * sides * np.arange(e))[:, None, None]).reshape(-1, 3)
    return verts, tris


def polygons(centre: np.ndarray, ex: np.ndarray, ey: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Flat ellipses (fans of ``n`` rim vertices) with semi-axes ``ex, ey`` (P, 3) about ``centre``."""
    p = len(centre)
    ang = 2.0 * np.pi * np.arange(n) / n
    rim = (
        centre[:, None] + np.cos(ang)[None, :, None] * ex[:, None] + np.sin(ang)[None, :, None] * ey[:, None]
    )
    verts = np.concatenate([centre[:, None], rim], axis=1).reshape(-1, 3)
    k = np.arange(n)
    fan = np.stack([np.zeros(n, np.int64), 1 + k, 1 + (k + 1) % n], 1)
    tris = (fan[None] + ((n + 1) * np.arange(p))[:, None, None]).reshape(-1, 3)
    return verts, tris


def icosphere(subdivisions: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Unit icosphere (vertices, triangles)."""
    t = (1.0 + 5**0.5) / 2.0
    v = np.array(
        [
            [-1, t, 0],
            [1, t, 0],
            [-1, -t, 0],
            [1, -t, 0],
            [0, -1, t],
            [0, 1, t],
            [0, -1, -t],
            [0, 1, -t],
            [t, 0, -1],
            [t, 0, 1],
            [-t, 0, -1],
            [-t, 0, 1],
        ],
        np.float64,
    )
    f = np.array(
        [
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ],
        np.int64,
    )
    for _ in range(subdivisions):
        verts = list(map(tuple, v))
        index = {}

        def mid(i, j, verts=verts, index=index):
            key = (min(i, j), max(i, j))
            if key not in index:
                verts.append(tuple((np.array(verts[i]) + np.array(verts[j])) / 2.0))
                index[key] = len(verts) - 1
            return index[key]

        nf = []
        for a, b, c in f:
            ab, bc, ca = mid(a, b), mid(b, c), mid(c, a)
            nf += [[a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca]]
        v, f = np.array(verts), np.array(nf, np.int64)
    return v / np.linalg.norm(v, axis=1, keepdims=True), f


def sample_surface(
    mesh: TriMesh, density_per_m2: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Area-uniform surface samples, ``Poisson(density · area)`` of them: (xyz, normals, face index)."""
    area = mesh.face_areas()
    n = rng.poisson(density_per_m2 * area.sum())
    face = rng.choice(len(area), size=n, p=area / area.sum()) if n else np.zeros(0, np.int64)
    face = np.sort(face)
    r1, r2 = rng.random(n), rng.random(n)
    s = np.sqrt(r1)
    a, b, c = (mesh.vertices[mesh.triangles[face, k]] for k in range(3))
    xyz = (1 - s)[:, None] * a + (s * (1 - r2))[:, None] * b + (s * r2)[:, None] * c
    nrm = np.cross(b - a, c - a)
    nrm /= np.maximum(np.linalg.norm(nrm, axis=1, keepdims=True), 1e-30)
    return xyz, nrm, face


def ply_bytes(mesh: TriMesh) -> bytes:
    """Binary little-endian PLY of a labelled mesh: float ``x y z`` per vertex; per face the vertex list,
    ``label`` (uchar), ``instance`` (uchar) and colour ``red green blue`` (uchar, the albedo).

    Written for :func:`sapling_jax.io.write_bytes`; open3d, trimesh and plyfile read it (extra face
    properties are ignored by readers that do not know them).
    """
    v = mesh.vertices.astype("<f4")
    fdt = np.dtype(
        [
            ("n", "u1"),
            ("v", "<i4", (3,)),
            ("label", "u1"),
            ("instance", "u1"),
            ("red", "u1"),
            ("green", "u1"),
            ("blue", "u1"),
        ]
    )
    f = np.empty(len(mesh), fdt)
    f["n"], f["v"] = 3, mesh.triangles
    f["label"], f["instance"] = mesh.labels, np.clip(mesh.instance, 0, 255)
    rgb = np.clip(np.round(mesh.albedo.astype(np.float64) * 255), 0, 255).astype(np.uint8)
    f["red"], f["green"], f["blue"] = rgb[:, 0], rgb[:, 1], rgb[:, 2]
    header = (
        "\n".join(
            [
                "ply",
                "format binary_little_endian 1.0",
                "comment sapling-jax synthetic ground truth",
                f"element vertex {len(v)}",
                "property float x",
                "property float y",
                "property float z",
                f"element face {len(f)}",
                "property list uchar int vertex_indices",
                "property uchar label",
                "property uchar instance",
                "property uchar red",
                "property uchar green",
                "property uchar blue",
                "end_header",
            ]
        )
        + "\n"
    )
    return header.encode("ascii") + v.tobytes() + f.tobytes()
