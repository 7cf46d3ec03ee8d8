"""VILENS g2o pose graphs: round trip, (t, R) information order, GNSS tags, rejected input."""

from __future__ import annotations

import numpy as np
import pytest

from sapling_jax.geometry import se3_exp, se3_inverse
from sapling_jax.io import InputError, PoseGraph, PoseGraphEdge, info_tR_to_Rt, read_pose_graph, write_pose_graph

S = np.sqrt(0.5)
INFO_21 = " ".join(["100 0 0 0 0 0", "100 0 0 0 0", "100 0 0 0", "1 0 0", "1 0", "1"])  # t block 100, R block 1


def _graph(n=6, seed=0):
    rng = np.random.default_rng(seed)
    T = se3_exp(rng.normal(size=(n, 6)) * [10, 10, 1, 0.5, 0.5, 2])
    ids = 2000 + np.arange(n)  # session 2
    A = rng.normal(size=(6, 6))
    info = A @ A.T + np.eye(6)
    edges = [PoseGraphEdge(ids[i], ids[i + 1], se3_inverse(T[i]) @ T[i + 1], info) for i in range(n - 1)]
    edges.append(PoseGraphEdge(ids[0], ids[-1], se3_inverse(T[0]) @ T[-1], info * 2, "loop"))
    return PoseGraph(ids, 1_700_000_000_000_000_007 + np.arange(n) * 10**8, T, edges,
                     np.array([51.7601, -1.2512, 83.25]), se3_exp(np.array([1, 2, 0, 0, 0, 0.3])), 7)


def test_round_trip(tmp_path):
    g = _graph()
    h = read_pose_graph(write_pose_graph(tmp_path / "slam_pose_graph.g2o", g))
    np.testing.assert_array_equal(h.ids, g.ids)
    np.testing.assert_array_equal(h.t_ns, g.t_ns)
    np.testing.assert_allclose(h.T, g.T, atol=1e-14)
    assert [(e.i, e.j, e.kind) for e in h.edges] == [(e.i, e.j, e.kind) for e in g.edges]
    for a, b in zip(h.edges, g.edges, strict=True):
        np.testing.assert_allclose(a.T_ij, b.T_ij, atol=1e-14)
        np.testing.assert_allclose(a.info_tR, b.info_tR, rtol=1e-15)
    np.testing.assert_array_equal(h.gnss_lla_ref, g.gnss_lla_ref)
    np.testing.assert_allclose(h.T_gnss_map, g.T_gnss_map, atol=1e-15)
    assert h.platform_id == 7


def test_hand_written_file_orders(tmp_path):
    p = tmp_path / "g.g2o"
    p.write_text("# a comment line\nPLATFORM_ID 1\nGNSS_LLA_REF 51.5 -1.25 80\n"
                 f"GNSS_LLA_TO_MAP 10 20 0 0 0 {S} {S}\n"
                 "VERTEX_SE3:QUAT_TIME 0 0 0 0 0 0 0 1 1700000000 5\n"
                 f"VERTEX_SE3:QUAT_TIME 1 1 0 0 0 0 {S} {S} 1700000001 000000010\n"
                 f"EDGE_SE3:QUAT 0 1 1 0 0 0 0 {S} {S} {INFO_21}\n"
                 f"EDGE_SE3:QUAT 1 0 -1 0 0 0 0 {-S} {S} {INFO_21}\n")
    g = read_pose_graph(p)
    np.testing.assert_array_equal(g.t_ns, [1_700_000_000_000_000_005, 1_700_000_001_000_000_010])
    rz90 = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    np.testing.assert_allclose(g.T[1, :3, :3], rz90, atol=1e-12)  # qx qy qz qw
    np.testing.assert_allclose(g.T_gnss_map[:3, :3], rz90, atol=1e-12)
    np.testing.assert_allclose(g.T_gnss_map[:3, 3], [10, 20, 0])
    e = g.edges[0]
    assert e.kind == "odometry" and g.edges[1].kind == "loop"
    # (t, R) order: the first three rows are translation; open3d/GTSAM (R, t) puts them last
    np.testing.assert_array_equal(np.diag(e.info_tR), [100, 100, 100, 1, 1, 1])
    np.testing.assert_array_equal(np.diag(info_tR_to_Rt(e.info_tR)), [1, 1, 1, 100, 100, 100])
    np.testing.assert_allclose(se3_inverse(g.T[0]) @ g.T[1], e.T_ij, atol=1e-12)


def test_upper_triangle_is_row_major(tmp_path):
    vals = np.arange(1, 22, dtype=float)
    p = tmp_path / "g.g2o"
    p.write_text("VERTEX_SE3:QUAT_TIME 0 0 0 0 0 0 0 1 0 0\nVERTEX_SE3:QUAT_TIME 1 0 0 0 0 0 0 1 1 0\n"
                 "EDGE_SE3:QUAT 0 1 0 0 0 0 0 0 1 " + " ".join(f"{v:g}" for v in vals) + "\n")
    with pytest.raises(InputError, match="positive semi-definite"):
        read_pose_graph(p)  # 1..21 is not PSD: rejected
    info = np.diag(np.arange(1, 7.0))
    info[0, 1] = info[1, 0] = 0.5
    info[2, 5] = info[5, 2] = 0.25
    iu = np.triu_indices(6)
    p.write_text("VERTEX_SE3:QUAT_TIME 0 0 0 0 0 0 0 1 0 0\nVERTEX_SE3:QUAT_TIME 1 0 0 0 0 0 0 1 1 0\n"
                 "EDGE_SE3:QUAT 0 1 0 0 0 0 0 0 1 " + " ".join(f"{v:g}" for v in info[iu]) + "\n")
    np.testing.assert_array_equal(read_pose_graph(p).edges[0].info_tR, info)
    assert info[iu][1] == 0.5 and info[iu][6] == 2  # row-major: I11 I12 … I16 I22 …


V0 = "VERTEX_SE3:QUAT_TIME 0 0 0 0 0 0 0 1 0 0\n"
BAD = {
    "unknown tag": (V0 + "VERTEX_SE3:QUAT 1 0 0 0 0 0 0 1\n", "unknown tag", 2),
    "truncated vertex": (V0 + "VERTEX_SE3:QUAT_TIME 1 0 0 0 0 0 0 1 5\n", "10 columns, expected 11", 2),
    "truncated edge": (V0 + "EDGE_SE3:QUAT 0 0 0 0 0 0 0 0 1 1 0 0\n", "expected 31", 2),
    "NaN": (V0 + "VERTEX_SE3:QUAT_TIME 1 nan 0 0 0 0 0 1 0 0\n", "not finite", 2),
    "quaternion": (V0 + "VERTEX_SE3:QUAT_TIME 1 0 0 0 0 0 0 2 0 0\n", "norm", 2),
    "duplicate vertex": (V0 + V0, "defined again", 2),
    "dangling edge": (V0 + f"EDGE_SE3:QUAT 0 9 0 0 0 0 0 0 1 {INFO_21}\n", "vertex 9", 2),
    "nsec range": ("VERTEX_SE3:QUAT_TIME 0 0 0 0 0 0 0 1 0 1000000000\n", "nsec", 1),
    "lla range": ("GNSS_LLA_REF 95 0 0\n", "out of range", 1),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_malformed(tmp_path, case):
    text, match, line = BAD[case]
    p = tmp_path / "g.g2o"
    p.write_text(text)
    with pytest.raises(InputError, match=match) as e:
        read_pose_graph(p)
    assert e.value.line == line and e.value.path == str(p)
