"""The labelled-mesh PLY that synth writes, read by a header-driven parser and checked against open3d."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import open3d as o3d


def read_mesh_face_labels(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Vertices, triangles and face labels of a binary PLY, parsed from its header (not by synth code)."""
    raw = path.read_bytes()
    end = raw.index(b"end_header\n") + len(b"end_header\n")
    header = raw[:end].decode("ascii").splitlines()
    n_v = int(next(h for h in header if h.startswith("element vertex")).split()[-1])
    n_f = int(next(h for h in header if h.startswith("element face")).split()[-1])
    face_props = header[header.index(next(h for h in header if h.startswith("element face"))) + 1: -1]
    assert face_props[0] == "property list uchar int vertex_indices"
    ply_types = {"uchar": "u1", "int": "<i4", "float": "<f4"}
    fdt = [("n", "u1"), ("v", "<i4", (3,))]
    fdt += [(p.split()[2], ply_types[p.split()[1]]) for p in face_props[1:]]
    v = np.frombuffer(raw, "<f4", 3 * n_v, end).reshape(n_v, 3)
    f = np.frombuffer(raw, np.dtype(fdt), n_f, end + 12 * n_v)
    assert np.all(f["n"] == 3)
    return v.astype(np.float64), f["v"].astype(np.int64), f["label"].astype(np.int64)



def test_mesh_ply_matches_open3d_and_labels_are_parts(tiny_world):
    path = tiny_world / "ground_truth" / "scene_summer.ply"
    v, f, lab = read_mesh_face_labels(path)
    mesh = o3d.io.read_triangle_mesh(str(path))
    assert np.array_equal(np.asarray(mesh.vertices), v) and np.array_equal(np.asarray(mesh.triangles), f)
    assert set(np.unique(lab).tolist()) == {0, 1, 2, 3}  # wood, leaf, ground, other
