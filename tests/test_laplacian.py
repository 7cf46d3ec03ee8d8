"""The one-ring Laplacian (Cao et al. 2010) against analytic truth and the references: the one-ring against
scipy's Delaunay, ``L x / M`` against the mean-curvature normal ``2 H n`` on a plane, a sphere and a cylinder,
the mass against the area, and both against ``robust_laplacian`` on the same points."""

from __future__ import annotations

import numpy as np
import pytest
import robust_laplacian
from scipy.spatial import ConvexHull, Delaunay

from sapling_jax.traits.laplacian import cotan_laplacian, fan_triangles, knn, one_ring, one_ring_laplacian

GOLDEN = np.pi * (1 + 5**0.5)


def fibonacci_sphere(n: int, r: float) -> np.ndarray:
    i = np.arange(n) + 0.5
    phi, theta = np.arccos(1 - 2 * i / n), GOLDEN * i
    return r * np.c_[np.cos(theta) * np.sin(phi), np.sin(theta) * np.sin(phi), np.cos(phi)]


def cylinder(n_around: int, n_along: int, r: float, h: float, seed: int = 0) -> np.ndarray:
    """A jittered grid on the open cylinder x² + y² = r², 0 ≤ z ≤ h (cells about square)."""
    rng = np.random.default_rng(seed)
    t = (np.arange(n_around)[None, :] + 0.5 * (np.arange(n_along)[:, None] % 2)) * 2 * np.pi / n_around
    z = np.broadcast_to(np.linspace(0, h, n_along)[:, None], t.shape)
    t = t + rng.uniform(-0.1, 0.1, t.shape) * 2 * np.pi / n_around
    return np.c_[r * np.cos(t.ravel()), r * np.sin(t.ravel()), z.ravel()]


def plane(n: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """A jittered square grid on the unit square, tilted out of the xy plane: (N, 3) points, (N, 2) in-plane."""
    rng = np.random.default_rng(seed)
    g = np.stack(np.meshgrid(np.arange(n), np.arange(n)), -1).reshape(-1, 2) + 0.5
    g = (g + rng.uniform(-0.3, 0.3, g.shape)) / n
    R = np.linalg.qr(rng.normal(size=(3, 3)))[0]
    return np.c_[g, np.zeros(len(g))] @ R.T + [1.0, -2.0, 0.5], g


def mean_curvature_normal(L, m, P) -> np.ndarray:
    return (L @ P) / m[:, None]


def check_laplacian(L, m) -> None:
    assert abs(L - L.T).max() < 1e-12 * abs(L).max()
    assert np.abs(np.asarray(L.sum(axis=1))).max() < 1e-10 * abs(L).max()
    assert np.all(m > 0)


def test_one_ring_is_the_delaunay_one_ring_of_the_projected_neighbours():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(200, 12, 2))
    ref = []
    for q in pts:
        tri = Delaunay(np.vstack([[0.0, 0.0], q]))
        ind, nb = tri.vertex_neighbor_vertices
        ref.append(set(nb[ind[0]:ind[1]] - 1))
    order, ring, nxt = one_ring(pts)
    for r, o, a, nx in zip(ref, order, ring, nxt):
        assert set(o[a]) == r
        hull = set(np.flatnonzero(nx >= 0))
        assert hull <= set(np.flatnonzero(a))
    # the origin inside the hull of its neighbours: a closed fan, every member has a successor
    inside = np.array([Delaunay(q).find_simplex(np.zeros(2)) >= 0 for q in pts])
    closed = (nxt >= 0).sum(axis=1) == ring.sum(axis=1)
    assert np.array_equal(closed, inside)


def test_a_point_beyond_its_neighbours_has_an_open_ring():
    q = np.array([[[1.0, 0.1], [1.0, -0.5], [2.0, 1.0], [0.5, 0.8], [1.5, -1.2]]])  # all at x > 0
    ref = Delaunay(np.vstack([[0.0, 0.0], q[0]]))
    ind, nb = ref.vertex_neighbor_vertices
    order, ring, nxt = one_ring(q)
    assert set(order[0][ring[0]]) == set(nb[ind[0]:ind[1]] - 1)
    assert (nxt[0][ring[0]] < 0).sum() == 1  # the open end


def test_knn_drops_the_point_itself_also_among_coincident_twins():
    P = np.array([[0.0, 0, 0], [0, 0, 0], [1, 0, 0], [0, 2, 0], [0, 0, 3]])
    nn = knn(P, 2)
    assert not np.any(nn == np.arange(5)[:, None])
    assert set(nn[0]) == {1, 2} and set(nn[1]) == {0, 2}


def test_plane_interior_has_zero_laplacian_and_the_mass_is_the_area():
    P, g = plane(30)
    interior = np.all(np.abs(g - 0.5) < 0.4, axis=1)
    L, m = one_ring_laplacian(P, 12, mollify=0.0)
    check_laplacian(L, m)
    # the cotangent Laplacian is exact on linear functions over a planar Delaunay one-ring ...
    assert np.abs(mean_curvature_normal(L, m, P)[interior]).max() < 1e-8
    L, m = one_ring_laplacian(P, 12)
    # ... up to the mollification (every length + ε): curvature < 10⁻² per metre, against 1/r of a 1 m sphere
    assert np.abs(mean_curvature_normal(L, m, P)[interior]).max() < 1e-2
    assert m.sum() == pytest.approx(ConvexHull(g).volume, rel=0.02)  # the hull, less edge triangles beyond k-NN fans


def test_sphere_gives_twice_the_mean_curvature_along_the_normal_as_robust_laplacian():
    r = 0.5
    P = fibonacci_sphere(2000, r)
    L, m = one_ring_laplacian(P, 12)
    check_laplacian(L, m)
    truth = 2.0 / r * P / r  # 2 H n, H = 1/r, outward n
    err = np.linalg.norm(mean_curvature_normal(L, m, P) - truth, axis=1) / (2.0 / r)
    assert np.median(err) < 0.01 and np.quantile(err, 0.9) < 0.2
    assert m.sum() == pytest.approx(4 * np.pi * r**2, rel=2e-3)
    Lr, Mr = robust_laplacian.point_cloud_laplacian(P, mollify_factor=1e-5, n_neighbors=30)
    mr = Mr.diagonal()
    assert np.median(np.abs(m - mr) / mr) < 0.01
    err_r = np.linalg.norm(mean_curvature_normal(Lr.tocsr(), mr, P) - truth, axis=1) / (2.0 / r)
    assert np.median(err) < 2 * np.median(err_r) + 1e-3
    assert np.median(np.abs(L - Lr).sum(axis=1).A.ravel() / np.abs(Lr).sum(axis=1).A.ravel()) < 0.05


def test_cylinder_gives_the_inverse_radius_along_the_radial_normal():
    r, h = 0.05, 0.6
    n_around = 40
    P = cylinder(n_around, int(h / (2 * np.pi * r / n_around)) + 1, r, h)
    L, m = one_ring_laplacian(P, 12)
    check_laplacian(L, m)
    mid = (P[:, 2] > 0.1 * h) & (P[:, 2] < 0.9 * h)
    radial = np.c_[P[:, :2] / r, np.zeros(len(P))]
    err = np.linalg.norm(mean_curvature_normal(L, m, P)[mid] - radial[mid] / r, axis=1) * r  # 2 H n = n / r
    assert np.median(err) < 0.05
    assert m[mid].sum() == pytest.approx(2 * np.pi * r * h * mid.mean(), rel=0.03)


def test_cotan_laplacian_of_given_triangles_is_robust_laplacians_mesh_laplacian():
    """A planar Delaunay mesh is its own intrinsic Delaunay triangulation: listed once per corner (as the soup of
    the vertices' fans lists it), its cotangent Laplacian and barycentric mass are ``robust_laplacian``'s (away
    from the hull, whose slivers its tufted cover flips)."""
    P, g = plane(12, seed=3)
    faces = Delaunay(g).simplices
    tri = np.vstack([faces, np.roll(faces, 1, axis=1), np.roll(faces, 2, axis=1)])
    L, m = cotan_laplacian(P, tri, mollify=0.0)
    Lr, Mr = robust_laplacian.mesh_laplacian(P, faces, mollify_factor=0.0)
    inner = np.all(np.abs(g - 0.5) < 0.3, axis=1)
    assert abs(L - Lr)[inner].max() < 1e-9 * abs(Lr).max()
    np.testing.assert_allclose(m[inner], Mr.diagonal()[inner], rtol=1e-9)
    assert m.sum() == pytest.approx(Mr.diagonal().sum(), rel=1e-12) == ConvexHull(g).volume
    # the fans of the points themselves are what one_ring_laplacian weighs
    L1, m1 = one_ring_laplacian(P, 12)
    L2, m2 = cotan_laplacian(P, fan_triangles(P, 12))
    assert abs(L1 - L2).max() == 0.0 and np.array_equal(m1, m2)


def test_nonnegative_and_soup_variants_are_laplacians_of_the_same_area():
    P = fibonacci_sphere(1500, 1.0)
    _, m0 = one_ring_laplacian(P, 12)
    for kw in ({"nonnegative": True}, {"soup": True}, {"soup": True, "nonnegative": True}):
        L, m = one_ring_laplacian(P, 12, **kw)
        check_laplacian(L, m)
        if kw.get("nonnegative"):
            off = L.tocoo()
            assert off.data[off.row != off.col].max() <= 0.0  # weights w_ij = −L_ij ≥ 0
        assert m.sum() == pytest.approx(m0.sum(), rel=1e-9)
        assert m.sum() == pytest.approx(4 * np.pi, rel=2e-3)


def test_degenerate_input_is_refused_or_finite():
    with pytest.raises(ValueError, match="at least 3"):
        one_ring_laplacian(np.zeros((2, 3)))
    P = np.repeat(fibonacci_sphere(200, 1.0), 2, axis=0)  # every point twice: zero-length edges
    L, m = one_ring_laplacian(P, 12)
    assert np.all(np.isfinite(L.data)) and np.all(np.isfinite(m)) and np.all(m >= 0)



@pytest.mark.parametrize("f", [0.3, 0.03])
def test_signed_weights_keep_a_collapsing_tube_free_of_axial_flow_clipped_ones_do_not(f):
    """A tube shrunk onto its axis (radius ``f r``, as after a contraction step) has mean curvature normal
    ``L x / M`` radial: the flow along the axis is zero. The fans of such a tube are slivers (a neighbour near
    the middle of the opposite edge, an angle near π); their cotangent weights are exact on linear functions only
    signed: setting the long edges' negative weights to 0 leaves the short edges' large positive ones unbalanced,
    an axial force ~ l / h that slides the points along the tube. ``robust_laplacian`` (intrinsic Delaunay flips
    remove the slivers) is the reference."""
    r = 0.006
    P = cylinder(5, 60, r, 0.45, seed=1) * [f, f, 1.0]  # 5 points around a 6 mm tube: the 8 mm voxel's sampling
    mid = (P[:, 2] > 0.1) & (P[:, 2] < 0.35)
    radial = np.c_[P[:, :2], np.zeros(len(P))] / (f * r)

    def axial_share(L):
        LP = L @ P
        return np.median(np.abs(LP[mid, 2]) / np.abs((LP[mid] * radial[mid]).sum(axis=1)))

    Lr, _ = robust_laplacian.point_cloud_laplacian(P, mollify_factor=1e-5, n_neighbors=30)
    signed = axial_share(one_ring_laplacian(P, 16, nonnegative=False)[0])
    clipped = axial_share(one_ring_laplacian(P, 16, nonnegative=True)[0])
    assert signed < 0.1 and signed < 1.5 * axial_share(Lr.tocsr()) + 0.01
    assert clipped > 1.0 > 10 * signed  # measured 4.1 and 21 against 0.047 and 0.0048
