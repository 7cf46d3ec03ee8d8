"""VILENS ``slam_pose_graph.g2o`` ↔ :class:`PoseGraph`.

Lines (quaternions ``qx qy qz qw``)::

    VERTEX_SE3:QUAT_TIME id x y z qx qy qz qw sec nsec        # T_map_base of pose id
    EDGE_SE3:QUAT i j x y z qx qy qz qw I11 I12 … I66        # T_ij = T_i⁻¹ T_j, 21 upper-triangular (t, R)
    GNSS_LLA_REF lat lon alt                                  # geodetic origin of the ENU frame
    GNSS_LLA_TO_MAP x y z qx qy qz qw                         # T_enu_map
    PLATFORM_ID n

``#`` starts a comment; any other tag is an error. Edges between consecutive ids are odometry, the
rest loop closures.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..geometry import R_to_quat_xyzw, make_T, quat_xyzw_to_R
from .atomic import write_text
from .errors import InputError
from .pose_graph import PoseGraph, PoseGraphEdge
from .stamps import ns_to_sec_nsec, sec_nsec_to_ns
from .text import data_lines, expect_columns, parse_float, parse_int

_IU = np.triu_indices(6)
_TAGS = ("VERTEX_SE3:QUAT_TIME", "EDGE_SE3:QUAT", "GNSS_LLA_REF", "GNSS_LLA_TO_MAP", "PLATFORM_ID")
HEADER = (
    "# VERTEX_SE3:QUAT_TIME id x y z qx qy qz qw sec nsec\n"
    "# EDGE_SE3:QUAT tail_id head_id factor_x factor_y factor_z factor_qx factor_qy factor_qz factor_qw info_matrix\n"
    "# Information matrix is a 21 element upper triangular matrix ordered (r, R) which is not the GTSAM ordering\n"
)


def _pose(tok: list[str], path, lineno: int) -> np.ndarray:
    v = [parse_float(t, path, lineno) for t in tok]
    q = np.asarray(v[3:7])
    if abs(np.linalg.norm(q) - 1.0) > 1e-3:
        raise InputError(path, f"quaternion norm {np.linalg.norm(q):.6g} is not 1", lineno)
    return make_T(quat_xyzw_to_R(q), np.asarray(v[:3]))


def info_from_upper(values: np.ndarray) -> np.ndarray:
    """Symmetric 6×6 from its 21 row-major upper-triangular entries."""
    M = np.zeros((6, 6))
    M[_IU] = values
    return M + np.triu(M, 1).T


def read_pose_graph(path: str | Path) -> PoseGraph:
    path = Path(path)
    vid, vt, vT, vline = [], [], [], {}
    edges, edge_lines = [], []
    lla_ref = T_gnss_map = platform = None
    for lineno, line in data_lines(path):
        tok = line.split()
        tag = tok[0]
        if tag == "VERTEX_SE3:QUAT_TIME":
            expect_columns(tok, 11, path, lineno, tag)
            i = parse_int(tok[1], path, lineno, "vertex id")
            if i in vline:
                raise InputError(path, f"vertex {i} defined again (first on line {vline[i]})", lineno)
            try:
                t = sec_nsec_to_ns(parse_int(tok[9], path, lineno, "sec"), parse_int(tok[10], path, lineno, "nsec"))
            except ValueError as e:
                raise InputError(path, str(e), lineno) from None
            vline[i] = lineno
            vid.append(i)
            vt.append(t)
            vT.append(_pose(tok[2:9], path, lineno))
        elif tag == "EDGE_SE3:QUAT":
            expect_columns(tok, 3 + 7 + 21, path, lineno, tag)
            i = parse_int(tok[1], path, lineno, "tail id")
            j = parse_int(tok[2], path, lineno, "head id")
            info = info_from_upper(np.asarray([parse_float(t, path, lineno, "information") for t in tok[10:]]))
            if np.linalg.eigvalsh(info).min() < -1e-9 * max(1.0, np.abs(info).max()):
                raise InputError(path, "information matrix is not positive semi-definite", lineno)
            kind = "odometry" if j == i + 1 else "loop"
            edges.append(PoseGraphEdge(i, j, _pose(tok[3:10], path, lineno), info, kind))
            edge_lines.append(lineno)
        elif tag == "GNSS_LLA_REF":
            expect_columns(tok, 4, path, lineno, tag)
            lla_ref = np.asarray([parse_float(t, path, lineno) for t in tok[1:]])
            if not (-90 <= lla_ref[0] <= 90 and -180 <= lla_ref[1] <= 180):
                raise InputError(path, f"GNSS_LLA_REF latitude/longitude out of range: {lla_ref[:2]}", lineno)
        elif tag == "GNSS_LLA_TO_MAP":
            expect_columns(tok, 8, path, lineno, tag)
            T_gnss_map = _pose(tok[1:], path, lineno)
        elif tag == "PLATFORM_ID":
            expect_columns(tok, 2, path, lineno, tag)
            platform = parse_int(tok[1], path, lineno, "platform id")
        else:
            raise InputError(path, f"unknown tag {tag!r}; expected one of {', '.join(_TAGS)}", lineno)
    for e, lineno in zip(edges, edge_lines, strict=True):
        for k in (e.i, e.j):
            if k not in vline:
                raise InputError(path, f"edge refers to vertex {k}, which is not defined", lineno)
    return PoseGraph(np.asarray(vid, np.int64), np.asarray(vt, np.int64), np.asarray(vT).reshape(-1, 4, 4), edges,
                     lla_ref, T_gnss_map, platform, {"source": str(path)})


def _xyz_quat(T: np.ndarray) -> str:
    return " ".join(f"{v:.17g}" for v in (*T[:3, 3], *R_to_quat_xyzw(T[:3, :3])))


def write_pose_graph(path: str | Path, g: PoseGraph) -> Path:
    """Write VILENS g2o (atomic), floats with 17 significant digits."""
    lines = [HEADER.rstrip("\n")]
    if g.platform_id is not None:
        lines.append(f"PLATFORM_ID {int(g.platform_id)}")
    if g.gnss_lla_ref is not None:
        lines.append("GNSS_LLA_REF " + " ".join(f"{v:.17g}" for v in np.asarray(g.gnss_lla_ref, np.float64)))
    if g.T_gnss_map is not None:
        lines.append("GNSS_LLA_TO_MAP " + _xyz_quat(np.asarray(g.T_gnss_map, np.float64)))
    sec, nsec = ns_to_sec_nsec(g.t_ns)
    for i, T, s, n in zip(g.ids, g.T, sec, nsec, strict=True):
        lines.append(f"VERTEX_SE3:QUAT_TIME {int(i)} {_xyz_quat(T)} {int(s)} {int(n)}")
    for e in g.edges:
        info = np.asarray(e.info_tR, np.float64)
        lines.append(f"EDGE_SE3:QUAT {int(e.i)} {int(e.j)} {_xyz_quat(np.asarray(e.T_ij, np.float64))} "
                     + " ".join(f"{v:.17g}" for v in info[_IU]))
    return write_text(path, "\n".join(lines) + "\n")
