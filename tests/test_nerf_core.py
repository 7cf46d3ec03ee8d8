"""NeRF building blocks against independent references: scipy trilinear interpolation, the instant-ngp
hash formula on Python integers, analytic volume rendering, quadrature on the sphere, brute force."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.test_util import check_grads
from scipy.interpolate import RegularGridInterpolator

from sapling_jax.io.cameras import CameraModel, undistort
from sapling_jax.io.cameras import distort as _distort
from sapling_jax.nerf.field import trunc_exp
from sapling_jax.nerf.hash_encoding import HashGridSpec, encode, init_tables
from sapling_jax.nerf.losses import distortion, packed_distortion
from sapling_jax.nerf.occupancy import init_grid, lookup, update_grid
from sapling_jax.nerf.rays import pixel_directions, ray_box
from sapling_jax.nerf.render import (
    composite,
    packed_composite,
    packed_median_depth,
    packed_normalised_median_depth,
    packed_weights,
    render_weights,
    segment_starts,
)
from sapling_jax.nerf.sampling import march, scatter_to_rays
from sapling_jax.nerf.sh import sh_encode

SPEC = HashGridSpec(n_levels=4, n_features=2, log2_table=12, base_resolution=4, max_resolution=32)


def _points(n, seed=0):
    return np.random.default_rng(seed).uniform(0, 1, (n, 3)).astype(np.float32)


def test_resolutions_follow_growth_factor():
    b = np.exp((np.log(32) - np.log(4)) / 3)
    assert SPEC.resolutions == tuple(int(np.floor(4 * b**i)) for i in range(4))
    assert SPEC.dense_levels[0] and not SPEC.dense_levels[-1]  # 5³ ≤ 4096 < 33³


@pytest.mark.parametrize("level", [0, 1])
def test_dense_level_matches_scipy_trilinear(level):
    """A one-to-one level is trilinear interpolation of the (N+1)³ vertex grid table[i + j(N+1) + k(N+1)²]."""
    tables = init_tables(jax.random.PRNGKey(1), SPEC, scale=1.0)
    n = SPEC.resolutions[level]
    assert SPEC.dense_levels[level]
    t = np.asarray(tables[level])
    i, j, k = np.meshgrid(*(np.arange(n + 1),) * 3, indexing="ij")
    vertex = t[i + j * (n + 1) + k * (n + 1) ** 2]  # (n+1, n+1, n+1, F)
    ref = RegularGridInterpolator((np.linspace(0, 1, n + 1),) * 3, vertex)
    x = np.concatenate([_points(500), [[0, 0, 0], [1, 1, 1], [1, 0, 0.5]]]).astype(np.float32)
    got = np.asarray(encode(tables, x, SPEC))[:, 2 * level:2 * level + 2]
    np.testing.assert_allclose(got, ref(x), atol=2e-5)


def test_hashed_level_uses_instant_ngp_hash():
    """A hashed level interpolates table[(i·1 ⊕ j·2654435761 ⊕ k·805459861) mod 2^32 mod T]."""
    tables = init_tables(jax.random.PRNGKey(2), SPEC, scale=1.0)
    level = SPEC.n_levels - 1
    n, T = SPEC.resolutions[level], SPEC.table_size
    t = np.asarray(tables[level])

    def h(i, j, k):
        return (((i * 1) ^ (j * 2654435761) ^ (k * 805459861)) % 2**32) % T

    x = _points(200, seed=3)
    got = np.asarray(encode(tables, x, SPEC))[:, 2 * level:]
    for p, g in zip(x.astype(np.float64), got, strict=True):
        q = p * n
        b = np.minimum(np.floor(q).astype(int), n - 1)
        f = q - b
        want = np.zeros(2)
        for c in np.ndindex(2, 2, 2):
            w = np.prod([f[a] if c[a] else 1 - f[a] for a in range(3)])
            want += w * t[h(b[0] + c[0], b[1] + c[1], b[2] + c[2])]
        np.testing.assert_allclose(g, want, atol=2e-5)


def _reference_encoding(t: np.ndarray, n: int, dense: bool, x: np.ndarray) -> np.ndarray:
    """One level by the instant-ngp definition on Python integers: trilinear blend of the 8 corner entries."""
    T = t.shape[0]
    out = np.zeros((len(x), t.shape[1]))
    for r, p in enumerate(x.astype(np.float64)):
        q = p * n
        b = np.minimum(np.floor(q).astype(int), n - 1)
        f = q - b
        for c in np.ndindex(2, 2, 2):
            i, j, k = (int(b[a] + c[a]) for a in range(3))
            hashed = ((i ^ (j * 2654435761) ^ (k * 805459861)) % 2**32) % T
            idx = i + j * (n + 1) + k * (n + 1) ** 2 if dense else hashed
            out[r] += np.prod([f[a] if c[a] else 1 - f[a] for a in range(3)]) * t[idx]
    return out


def test_traced_levels_encode_any_n_max_with_one_compile():
    """With ``N_l`` traced (``levels``), one compiled encoder serves grids of different N_max with the same dense
    levels (N_max 32 and 40: N_l 4, 8, 16, 32 and 4, 8, 18, 40) and matches the definition level by level; a grid
    with other dense levels (N_max 12: all four) is a second program."""
    from sapling_jax.nerf.compile_log import CompileLog

    tables = init_tables(jax.random.PRNGKey(4), SPEC, scale=1.0)
    x = np.concatenate([_points(60, seed=5), [[0, 0, 0], [1, 1, 1], [1, 0, 0.5]]]).astype(np.float32)
    fn = jax.jit(lambda tab, x, levels, spec: encode(tab, x, spec, levels=levels), static_argnums=3)
    counts = []
    for n_max in (32, 40, 12):
        spec = HashGridSpec(4, 2, 12, 4, n_max)
        with CompileLog() as log:
            got = np.asarray(fn(tables, x, spec.levels(), spec.shared()))
        counts.append(log.count("compile", "jit(<lambda>)"))
        for level, (n, dense) in enumerate(zip(spec.resolutions, spec.dense_levels, strict=True)):
            want = _reference_encoding(np.asarray(tables[level]), n, dense, x)
            np.testing.assert_allclose(got[:, 2 * level:2 * level + 2], want, atol=2e-5)
    assert [HashGridSpec(4, 2, 12, 4, m).dense_levels for m in (32, 40, 12)] == [(True, True, False, False)] * 2 + [
        (True,) * 4]
    assert HashGridSpec(4, 2, 12, 4, 32).resolutions != HashGridSpec(4, 2, 12, 4, 40).resolutions
    assert counts == [1, 0, 1]
    with pytest.raises(ValueError, match="no N_max"):
        _ = SPEC.shared().resolutions


def test_render_spec_boxes_are_traced_leaves():
    """A RenderSpec is a pytree whose boxes and step are leaves: specs of other boxes run one compiled program,
    and the step is the float64 ``diag(aabb) / n_steps``; the static fields are the tree's structure."""
    from sapling_jax.nerf.compile_log import CompileLog
    from sapling_jax.nerf.renderer import RenderSpec

    a = RenderSpec(((-0.5, -0.5, -0.5), (0.5, 0.5, 0.5)), ((-0.5,) * 3, (0.5,) * 3), 64, 4096)
    b = RenderSpec(((-0.6, -0.4, -0.7), (0.5, 0.6, 0.3)), ((-0.7,) * 3, (0.6,) * 3), 64, 4096)
    assert a.step == pytest.approx(np.sqrt(3) / 64) and b.step == pytest.approx(np.sqrt(1.1**2 + 1 + 1) / 64)
    fn = jax.jit(lambda s: (s.step * 1.0, jnp.asarray(s.aabb)[1] - jnp.asarray(s.aabb)[0], s.n_steps))
    with CompileLog() as log:
        for s in (a, b):
            step, size, n = fn(s)
            np.testing.assert_allclose(step, s.step, rtol=1e-6)
            np.testing.assert_allclose(size, np.subtract(*s.aabb[::-1]), rtol=1e-6)
            assert n == 64
    assert log.count("compile", "jit(<lambda>)") == 1
    c = RenderSpec(a.aabb, a.grid_box, 32, 4096)
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b) != jax.tree_util.tree_structure(c)
    assert jax.tree_util.tree_map(lambda v: v, b) == b and hash(a) != hash(b)


def test_encoding_gradients_match_finite_differences():
    with jax.enable_x64(True):
        tables = init_tables(jax.random.PRNGKey(0), SPEC, scale=1.0).astype(jnp.float64)
        x = jnp.asarray(np.random.default_rng(4).uniform(0.05, 0.95, (6, 3)))
        check_grads(lambda tb: encode(tb, x, SPEC), (tables,), order=1, modes=["rev"], atol=1e-6, rtol=1e-6)
        check_grads(lambda xx: encode(tables, xx, SPEC), (x,), order=1, modes=["rev"], eps=1e-7, atol=1e-4,
                    rtol=1e-4)


def test_trunc_exp_value_and_clipped_gradient():
    np.testing.assert_allclose(trunc_exp(jnp.float32(2.0)), np.exp(2.0), rtol=1e-6)
    assert np.isclose(jax.grad(trunc_exp)(jnp.float32(3.0)), np.exp(3.0), rtol=1e-6)
    assert np.isclose(jax.grad(trunc_exp)(jnp.float32(20.0)), np.exp(15.0), rtol=1e-5)


def test_spherical_harmonics_are_orthonormal():
    """∫ Y_i Y_j dω = δ_ij by Gauss–Legendre × uniform-φ quadrature (exact for these polynomials)."""
    u, wu = np.polynomial.legendre.leggauss(12)
    phi = np.arange(24) * 2 * np.pi / 24
    cu, cp = np.meshgrid(u, phi, indexing="ij")
    s = np.sqrt(1 - cu**2)
    d = np.stack([s * np.cos(cp), s * np.sin(cp), cu], -1).reshape(-1, 3)
    w = (wu[:, None] * np.full_like(cp, 2 * np.pi / 24)).reshape(-1)
    Y = np.asarray(sh_encode(jnp.asarray(d), 4), np.float64)
    gram = (Y * w[:, None]).T @ Y
    np.testing.assert_allclose(gram, np.eye(16), atol=1e-5)


def test_weights_match_analytic_constant_density():
    """Constant σ on [a, b]: A = 1 − e^{−σ(b−a)} and E[t | hit] = a + 1/σ − L e^{−σL}/(1 − e^{−σL})."""
    with jax.enable_x64(True):  # float64 so that only the quadrature differs from the integral
        a, b, sigma, n = 1.0, 1.5, 4.0, 4000
        delta = (b - a) / n
        t = a + (np.arange(n) + 0.5) * delta
        w, trans = render_weights(jnp.full((1, n), sigma), jnp.full((1, n), delta))
        rgb = jnp.broadcast_to(jnp.array([0.2, 0.4, 0.6]), (1, n, 3))
        color, depth, acc = composite(w, rgb, jnp.asarray(t)[None], jnp.ones((1, 3)))
        L = b - a
        assert float(acc[0]) == pytest.approx(1 - np.exp(-sigma * L), rel=1e-9)
        want_depth = a + 1 / sigma - L * np.exp(-sigma * L) / (1 - np.exp(-sigma * L))
        assert float(depth[0]) == pytest.approx(want_depth, abs=1e-6)
        want_color = np.array([0.2, 0.4, 0.6]) * (1 - np.exp(-sigma * L)) + np.exp(-sigma * L)
        np.testing.assert_allclose(np.asarray(color[0]), want_color, atol=1e-9)
        assert float(trans[0, -1]) == pytest.approx(np.exp(-sigma * (L - delta)), rel=1e-9)


def test_weights_sum_at_most_one_for_random_densities():
    rng = np.random.default_rng(0)
    sigma = jnp.asarray(rng.exponential(50.0, (64, 128)) * (rng.uniform(size=(64, 128)) < 0.3))
    w, _ = render_weights(sigma, jnp.full_like(sigma, 0.01))
    assert np.all(np.asarray(w) >= 0)
    assert np.all(np.asarray(w.sum(-1)) <= 1 + 1e-6)


def test_distortion_matches_pairwise_definition():
    rng = np.random.default_rng(1)
    w = rng.uniform(0, 0.1, (3, 20))
    t = np.sort(rng.uniform(0, 2, (3, 20)), axis=1)
    delta = 0.05
    brute = (w[:, :, None] * w[:, None, :] * np.abs(t[:, :, None] - t[:, None, :])).sum((1, 2))
    brute += (w**2).sum(1) * delta / 3
    got = distortion(jnp.asarray(w), jnp.asarray(t), delta, jnp.ones(3, bool))
    assert float(got) == pytest.approx(brute.mean(), rel=1e-5)


def _packed(values: np.ndarray, counts: np.ndarray, budget: int):
    """Rows ``values (R, S, ...)`` truncated to ``counts`` samples each, packed in ray order and padded."""
    ray = np.concatenate([np.full(c, i) for i, c in enumerate(counts)])
    k = np.concatenate([np.arange(c) for c in counts])
    pad = budget - len(ray)
    packed = np.concatenate([values[ray, k], np.zeros((pad, *values.shape[2:]))])
    return packed, np.concatenate([ray, np.zeros(pad, int)]), np.arange(budget) < len(ray)


def test_packed_compositing_matches_dense_rows():
    """Segmented scans over the packed buffer give the per-ray dense weights, colour, depth, A and the
    pairwise distortion; the median depth is where the opacity of the piecewise-constant density reaches ½."""
    rng = np.random.default_rng(4)
    r, s = 7, 30
    counts = np.array([30, 0, 5, 17, 1, 30, 12])
    sigma = rng.exponential(20.0, (r, s))
    t = rng.uniform(0.5, 1.0, (r, 1)) + (np.arange(s) + 0.5) * 0.02  # marcher layout, step 0.02
    rgb = rng.uniform(0, 1, (r, s, 3))
    live = np.arange(s)[None] < counts[:, None]
    sig = np.where(live, sigma, 0.0)
    w_dense, _ = render_weights(jnp.asarray(sig), jnp.full((r, s), 0.02))
    bg = rng.uniform(0, 1, (r, 3))
    c_d, d_d, a_d = composite(w_dense, jnp.asarray(rgb), jnp.asarray(t), jnp.asarray(bg))
    budget = int(counts.sum()) + 9
    sig_p, ray, mask = _packed(sigma, counts, budget)
    t_p, rgb_p = _packed(t, counts, budget)[0], _packed(rgb, counts, budget)[0]
    first = segment_starts(jnp.asarray(ray), jnp.asarray(mask))
    w = packed_weights(jnp.asarray(np.where(mask, sig_p * 0.02, 0.0)), first)
    seg = jnp.asarray(np.where(mask, ray, r))
    c, d, a = packed_composite(w, jnp.asarray(rgb_p), jnp.asarray(t_p), seg, r, jnp.asarray(bg))
    np.testing.assert_allclose(np.asarray(w)[mask], np.asarray(w_dense)[live], atol=1e-6)
    np.testing.assert_allclose(np.asarray(a), np.asarray(a_d), atol=1e-6)
    np.testing.assert_allclose(np.asarray(c), np.asarray(c_d), atol=1e-5)
    hit = counts > 0
    np.testing.assert_allclose(np.asarray(d)[hit], np.asarray(d_d)[hit], atol=1e-5)
    got = packed_distortion(w, jnp.asarray(t_p), first, seg, 0.02, jnp.ones(r, bool))
    wd, td = np.asarray(w_dense, np.float64), t
    brute = (wd[:, :, None] * wd[:, None, :] * np.abs(td[:, :, None] - td[:, None, :])).sum((1, 2))
    brute += (wd**2).sum(1) * 0.02 / 3
    assert float(got) == pytest.approx(brute.mean(), rel=1e-4)
    tau_p = jnp.asarray(np.where(mask, sig_p * 0.02, 0.0))
    med = np.asarray(packed_median_depth(w, tau_p, jnp.asarray(t_p), first, seg, r, 0.02))
    for i in range(r):  # brute force: bisect 1 − T(t) = ½ on the piecewise-constant density of each row
        edges = t[i, :counts[i]] - 0.01
        if counts[i] == 0 or sig[i].sum() * 0.02 < np.log(2):
            assert np.isinf(med[i])
            continue

        def opacity(x, i=i, edges=edges):
            inside = np.clip(x - edges, 0.0, 0.02)
            return 1 - np.exp(-np.sum(sig[i, :counts[i]] * inside))

        a, b = edges[0], edges[-1] + 0.02
        for _ in range(60):
            a, b = (a, (a + b) / 2) if opacity((a + b) / 2) >= 0.5 else ((a + b) / 2, b)
        assert med[i] == pytest.approx(a, abs=1e-5)


def test_normalised_median_is_where_opacity_reaches_half_the_accumulation():
    """Brute force on piecewise-constant densities, half of the rays never half opaque (a sub-pixel twig):
    ``1 − T(t*) = A/2``; ``inf`` for a ray with no sample; the median depth where ``A ≥ ½``."""
    rng = np.random.default_rng(7)
    r, s, delta = 8, 24, 0.02
    counts = np.array([24, 0, 6, 13, 1, 24, 9, 3])
    scale = np.where(np.arange(r) % 2 == 0, 40.0, 0.8)[:, None]  # dense rows and faint ones (A < ½)
    sigma = rng.exponential(1.0, (r, s)) * scale
    t = rng.uniform(0.5, 1.0, (r, 1)) + (np.arange(s) + 0.5) * delta
    budget = int(counts.sum()) + 5
    sig_p, ray, mask = _packed(sigma, counts, budget)
    t_p = _packed(t, counts, budget)[0]
    first = segment_starts(jnp.asarray(ray), jnp.asarray(mask))
    tau_p = jnp.asarray(np.where(mask, sig_p * delta, 0.0))
    w = packed_weights(tau_p, first)
    seg = jnp.asarray(np.where(mask, ray, r))
    acc = packed_composite(w, jnp.zeros((budget, 3)), jnp.asarray(t_p), seg, r, jnp.zeros((r, 3)))[2]
    got = np.asarray(packed_normalised_median_depth(w, tau_p, jnp.asarray(t_p), first, seg, r, delta, acc))
    med = np.asarray(packed_median_depth(w, tau_p, jnp.asarray(t_p), first, seg, r, delta))
    assert np.any(np.asarray(acc)[counts > 0] < 0.5)
    for i in range(r):
        if counts[i] == 0:
            assert np.isinf(got[i])
            continue
        edges = t[i, :counts[i]] - delta / 2
        total = 1 - np.exp(-sigma[i, :counts[i]].sum() * delta)

        def opacity(x, i=i, edges=edges):
            return 1 - np.exp(-np.sum(sigma[i, :counts[i]] * np.clip(x - edges, 0.0, delta)))

        a, b = edges[0], edges[-1] + delta
        for _ in range(60):
            a, b = (a, (a + b) / 2) if opacity((a + b) / 2) >= total / 2 else ((a + b) / 2, b)
        assert got[i] == pytest.approx(a, abs=1e-4), i
        if total >= 0.5 + 1e-3 and total > 1 - 1e-6:
            assert med[i] == pytest.approx(got[i], abs=1e-4)


def test_background_point_is_where_the_ray_leaves_the_sphere():
    """``u`` lies on the ray and on the unit sphere about the centre; far away (R → ∞) it is the direction."""
    from sapling_jax.nerf.renderer import background_point

    rng = np.random.default_rng(3)
    o = rng.uniform(-1, 1, (50, 3))
    d = rng.normal(size=(50, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c, R = np.array([0.2, -0.1, 0.3]), 4.0
    u = np.asarray(background_point(jnp.asarray(o), jnp.asarray(d), jnp.asarray(c), R), np.float64)
    x = c + R * u
    t = np.sum((x - o) * d, axis=1)
    assert np.all(t > 0)
    np.testing.assert_allclose(o + t[:, None] * d, x, atol=1e-5)
    far = np.asarray(background_point(jnp.asarray(o), jnp.asarray(d), jnp.asarray(c), 1e5))
    np.testing.assert_allclose(far, d, atol=1e-4)


def test_ray_box_slab_test():
    o = jnp.array([[0.0, 0.0, -2.0], [0.0, 3.0, -2.0], [0.5, 0.5, 0.5]])
    d = jnp.array([[0.0, 0.0, 1.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
    near, far = ray_box(o, d, jnp.array([[-1.0, -1, -1], [1.0, 1, 1]]))
    np.testing.assert_allclose(np.asarray(near)[[0, 2]], [1.0, 0.0], atol=1e-6)
    np.testing.assert_allclose(np.asarray(far)[[0, 2]], [3.0, 0.5], atol=1e-6)
    assert float(near[1]) >= float(far[1])  # missed


def test_undistortion_inverts_opencv_model():
    rng = np.random.default_rng(2)
    x, y = rng.uniform(-0.6, 0.6, 200), rng.uniform(-0.6, 0.6, 200)
    for model, k in (("OPENCV", np.array([-0.1, 0.02, 0.003, -0.002])),
                     ("OPENCV_FISHEYE", np.array([0.05, -0.01, 0.002, 0.0]))):
        xd, yd = _distort(x, y, model, k)
        ux, uy = undistort(xd, yd, model, k)
        np.testing.assert_allclose(ux, x, atol=1e-7)
        np.testing.assert_allclose(uy, y, atol=1e-7)


def test_pixel_directions_pinhole():
    cam = CameraModel(4, 2, 10.0, 20.0, 2.0, 1.0)
    d = pixel_directions(cam)
    np.testing.assert_allclose(d[0], [(0.5 - 2) / 10, (0.5 - 1) / 20, 1.0])
    np.testing.assert_allclose(d[7], [(3.5 - 2) / 10, (1.5 - 1) / 20, 1.0])


def test_compacted_march_equals_dense_samples():
    """With a partly empty grid, compacted samples land exactly on the valid (ray, step) slots."""
    grid = init_grid(8)
    bits = np.zeros((8, 8, 8), bool)
    bits[2:6, 2:6, 2:6] = True
    grid = grid.replace(bitfield=jnp.asarray(bits))
    r, s = 16, 64
    rng = np.random.default_rng(3)
    o = np.tile([0.5, 0.5, -1.0], (r, 1)) + rng.normal(0, 0.1, (r, 3)) * [1, 1, 0]
    d = np.tile([0.0, 0.0, 1.0], (r, 1))
    box = jnp.array([[0.0, 0, 0], [1.0, 1, 1]])
    near, far = ray_box(jnp.asarray(o), jnp.asarray(d), box)
    step = float(np.sqrt(3) / s)
    full = march(None, jnp.asarray(o), jnp.asarray(d), near, far, grid, box, s, r * s, step)
    t = np.asarray(full.t)
    x = o[:, None] + t[..., None] * d[:, None]
    want = (t < np.asarray(far)[:, None]) & np.asarray(lookup(grid, jnp.asarray(x)))
    got = np.asarray(scatter_to_rays(jnp.ones(r * s), full, r, s)) > 0
    np.testing.assert_array_equal(got, want)
    assert np.asarray(full.ray_complete).all()
    small = march(None, jnp.asarray(o), jnp.asarray(d), near, far, grid, box, s, int(want.sum()) // 2, step)
    complete = np.asarray(small.ray_complete)
    counts = want.sum(1)
    np.testing.assert_array_equal(complete, np.cumsum(counts) <= int(want.sum()) // 2)


def test_occupancy_update_marks_dense_region():
    def density(x):  # a ball of radius 0.2 at the centre
        return jnp.where(jnp.linalg.norm(x - 0.5, axis=-1) < 0.2, 100.0, 0.0)

    grid = update_grid(init_grid(16), density, jax.random.PRNGKey(0), 16**3, 0.01, all_cells=True)
    c = (np.stack(np.meshgrid(*(np.arange(16),) * 3, indexing="ij"), -1) + 0.5) / 16
    r = np.linalg.norm(c - 0.5, axis=-1)
    bits = np.asarray(grid.bitfield)
    assert bits[r < 0.12].all()  # cells well inside the ball
    assert not bits[r > 0.3].any()  # cells well outside
    decayed = update_grid(grid, lambda x: jnp.zeros(x.shape[0]), jax.random.PRNGKey(1), 16**3, 0.01,
                          all_cells=True)
    np.testing.assert_allclose(np.asarray(decayed.density), 0.95 * np.asarray(grid.density), rtol=1e-6)


def test_lidar_depth_map_of_a_plane():
    """Points on the plane z = 2 (camera frame) give ray depth 2·‖(x, y, 1)‖ at the pixels they hit."""
    from sapling_jax.nerf.data import lidar_depth_map

    cam = CameraModel(20, 10, 100.0, 100.0, 10.0, 5.0)  # narrow pixels: depth varies < 0.1 % inside one
    T = np.eye(4)
    T[:3, 3] = [1.0, -2.0, 0.5]
    g = np.stack(np.meshgrid(np.linspace(-0.25, 0.25, 400), np.linspace(-0.12, 0.12, 200)), -1).reshape(-1, 2)
    pts_cam = np.column_stack([g, np.full(len(g), 2.0)])
    depth = lidar_depth_map(pts_cam + T[:3, 3], cam, T)
    d = pixel_directions(cam).reshape(10, 20, 3)
    want = 2.0 * np.linalg.norm(d, axis=-1)
    assert (depth > 0).mean() > 0.95
    hit = depth > 0
    np.testing.assert_allclose(depth[hit], want[hit], rtol=2e-3)
