"""The Mip-NeRF 360 distortion loss on the normalised ray distance ``s = (t − t_n)/(t_f − t_n)``: against the
pairwise O(S²) definition and the analytic value of a uniform weight histogram, invariant to the scene's scale
through the renderer (where the scene-unit form scales with it), and blind to padding rays and samples."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from omegaconf import OmegaConf

from sapling_jax.io.errors import InputError
from sapling_jax.nerf.losses import distortion, packed_distortion
from sapling_jax.nerf.occupancy import init_grid
from sapling_jax.nerf.render import packed_normalised_distance, packed_weights, segment_starts
from sapling_jax.nerf.renderer import RenderSpec, render_rays
from sapling_jax.nerf.train import distortion_space


def pairwise(w: np.ndarray, s: np.ndarray, ds: np.ndarray) -> np.ndarray:
    """``Σ_ij w_i w_j |s_i − s_j| + ⅓ Σ_i w_i² Δs_i`` per row, the O(S²) definition (float64)."""
    return (w[:, :, None] * w[:, None, :] * np.abs(s[:, :, None] - s[:, None, :])).sum((1, 2)) + (
        w**2 * ds).sum(1) / 3


@jax.jit
def normalised_loss(w, t, t_near, t_far, seg, first, delta, mask):
    """The loss as the trainer takes it: :func:`packed_normalised_distance` then :func:`packed_distortion`."""
    s, ds = packed_normalised_distance(t, t_near, t_far, seg, delta)
    return packed_distortion(w, s, first, seg, ds, mask)


def packed(values: np.ndarray, counts: np.ndarray, budget: int, fill: float = 0.0) -> np.ndarray:
    """Rows ``values (R, S)`` cut to ``counts`` samples each, in ray order, padded with ``fill`` to ``budget``."""
    flat = np.concatenate([values[i, :c] for i, c in enumerate(counts)])
    return np.concatenate([flat, np.full(budget - len(flat), fill)])


def test_uniform_weights_over_the_ray_give_one_third():
    """``w_i = 1/S`` at the midpoints of ``S`` equal intervals of ``[0, 1]``: ``∫∫|u − v| du dv = ⅓``, and the
    quadrature is exact, inter ``(S² − 1)/(3S²)`` plus intra ``1/(3S²)``, for any ray length."""
    budget = 64
    for n_steps, t_near, length in ((1, 0.0, 1.0), (7, 2.5, 0.3), (64, 10.0, 40.0)):
        delta = length / n_steps
        t = np.zeros(budget)
        t[:n_steps] = t_near + (np.arange(n_steps) + 0.5) * delta
        seg = jnp.asarray(np.where(np.arange(budget) < n_steps, 0, 1))  # one ray, then padding (segment R = 1)
        first = jnp.arange(budget) == 0

        ray = (jnp.asarray(t, jnp.float32), jnp.asarray([t_near], jnp.float32),
               jnp.asarray([t_near + length], jnp.float32), seg, first, jnp.float32(delta), jnp.ones(1, bool))
        w = np.zeros(budget, np.float32)
        w[:n_steps] = 1.0 / n_steps
        assert float(normalised_loss(jnp.asarray(w), *ray)) == pytest.approx(1.0 / 3.0, rel=1e-5)
        if n_steps > 1:  # two samples at the ends carrying a and b: 2ab|s_1 − s_2| + ⅓ (a² + b²) Δs
            w = np.zeros(budget, np.float32)
            w[0], w[n_steps - 1] = 0.3, 0.5
            expect = 2 * 0.3 * 0.5 * (n_steps - 1) / n_steps + (0.3**2 + 0.5**2) / (3 * n_steps)
            assert float(normalised_loss(jnp.asarray(w), *ray)) == pytest.approx(expect, rel=1e-5)


def test_packed_normalised_distortion_matches_pairwise_definition():
    """Rays with their own intervals ``[t_n, t_f]`` (one shorter than a step: ``ℓ = δ``), some without samples,
    packed and padded with garbage: the O(S) segmented form equals the O(S²) sum on ``s = (t − t_n)/ℓ``."""
    rng = np.random.default_rng(3)
    r, n, delta = 6, 40, 0.05
    counts = np.array([40, 0, 13, 1, 27, 40])
    t_near = rng.uniform(0.2, 3.0, r)
    t_near[3] = 1.0
    u = rng.uniform(0, 1, (r, 1))
    t = t_near[:, None] + (np.arange(n) + u) * delta
    t_far = t_near + counts * delta + u[:, 0] * 0.5 * delta  # the last sample lies inside [t_n, t_f)
    t_far[3] = t_near[3] + 0.4 * delta  # a grazing ray: chord shorter than one step
    t[3, 0] = t_near[3] + 0.1 * delta
    sigma = rng.exponential(15.0, (r, n))
    budget = int(counts.sum()) + 11
    tau = packed(sigma * delta, counts, budget)
    ray = packed(np.repeat(np.arange(r)[:, None], n, 1), counts, budget, fill=r).astype(np.int32)
    mask = ray < r
    first, w = jax.jit(lambda ray, mask, tau: (segment_starts(ray, mask), packed_weights(tau, segment_starts(
        ray, mask))))(jnp.asarray(np.where(mask, ray, 0)), jnp.asarray(mask), jnp.asarray(tau))
    t_p = packed(t, counts, budget, fill=123.0)  # padding samples carry arbitrary depths
    got = normalised_loss(w, jnp.asarray(t_p), jnp.asarray(t_near), jnp.asarray(t_far), jnp.asarray(ray),
                          first, delta, jnp.ones(r, bool))
    _, ds = jax.jit(packed_normalised_distance)(jnp.asarray(t_p), jnp.asarray(t_near), jnp.asarray(t_far),
                                                jnp.asarray(ray), delta)

    w_np = np.asarray(w, np.float64)
    w_dense = np.zeros((r, n))
    for i, c in enumerate(counts):
        start = int(counts[:i].sum())
        w_dense[i, :c] = w_np[start:start + c]
    length = np.maximum(t_far - t_near, delta)[:, None]
    brute = pairwise(w_dense, (t - t_near[:, None]) / length, np.broadcast_to(delta / length, (r, n)))
    assert float(got) == pytest.approx(brute.mean(), rel=1e-5)
    assert float(np.asarray(ds)[np.flatnonzero(ray == 3)[0]]) == pytest.approx(1.0)  # ℓ = δ on the grazing ray
    dense = jax.jit(distortion)(jnp.asarray(w_dense), jnp.asarray((t - t_near[:, None]) / length),
                                jnp.asarray(delta / length), jnp.ones(r, bool))
    assert float(dense) == pytest.approx(brute.mean(), rel=1e-5)


class SlabField:
    """A stand-in for the radiance field: density ``k`` inside two slabs of grid-box coordinates ``x01``, grey
    colour. In a scene ``c`` times larger the same optical thickness needs ``σ/c``: ``k`` is the parameter."""

    def apply(self, params, x01, dirs, image_idx):
        z = x01[:, 2]
        inside = ((z > 0.30) & (z < 0.42)) | ((z > 0.55) & (z < 0.60))
        return jnp.where(inside, params["k"], 0.02 * params["k"]), jnp.full(x01.shape, 0.5)


@jax.jit
def _render(params, o, d, jitter, active, spec):
    out = render_rays(SlabField(), params, o, d, jnp.zeros(len(o), jnp.int32), init_grid(8), spec, active=active,
                      jitter=jitter)
    mask = out["ray_complete"] & active
    s, ds = packed_normalised_distance(out["t"], out["t_near"], out["t_far"], out["segment"], spec.step)
    out["normalised"] = packed_distortion(out["weights"], s, out["first"], out["segment"], ds, mask)
    out["metric"] = packed_distortion(out["weights"], out["t"], out["first"], out["segment"], spec.step, mask)
    return out


def render_scene(scale: float, n_active: int = 64):
    """``R = 64`` rays from above into a unit box ``scale`` times larger, fixed jitter, fully occupied grid, the
    first ``n_active`` active; one compiled program for every scale (the spec's boxes are traced)."""
    rng = np.random.default_rng(0)
    r = 64
    xy = rng.uniform(-0.4, 0.4, (r, 2))
    o = np.concatenate([xy, np.full((r, 1), 1.5)], 1)
    tgt = np.concatenate([rng.uniform(-0.5, 0.5, (r, 2)), np.full((r, 1), -0.5)], 1)
    d = (tgt - o) / np.linalg.norm(tgt - o, axis=1, keepdims=True)
    box = ((-0.5 * scale,) * 3, (0.5 * scale,) * 3)
    spec = RenderSpec(box, box, n_steps=96, budget=r * 96)
    out = _render({"k": jnp.float32(40.0 / scale)}, jnp.asarray(o * scale, jnp.float32), jnp.asarray(d, jnp.float32),
                  jnp.asarray(rng.uniform(0, 1, (r, 1)), jnp.float32), jnp.arange(r) < n_active, spec)
    return out, spec


def test_rendered_distortion_is_invariant_to_the_scene_scale():
    """The same scene rendered at scales 1, 8 and 1/4 (powers of two: the marcher's samples are the same, bit for
    bit): the normalised loss is unchanged, the scene-unit loss scales by ``c``."""
    base_out, base_spec = render_scene(1.0)
    assert bool(base_out["ray_complete"].all()) and float(jnp.min(base_out["acc"])) > 0.5  # every ray sees the slabs
    n0, m0 = float(base_out["normalised"]), float(base_out["metric"])
    assert n0 > 1e-3
    for c in (8.0, 0.25):
        out, _ = render_scene(c)
        np.testing.assert_allclose(np.asarray(out["weights"]), np.asarray(base_out["weights"]), atol=1e-6)
        n, m = float(out["normalised"]), float(out["metric"])
        assert n == pytest.approx(n0, rel=1e-5)
        assert m == pytest.approx(c * m0, rel=1e-5)


def test_padding_rays_contribute_nothing():
    """Rays beyond ``n_active`` get no samples and, masked, leave the loss of the active rays as if rendered
    alone; their ``t_far = t_near`` gives no division by zero."""
    full, spec = render_scene(1.0)
    part, _ = render_scene(1.0, n_active=40)
    assert not bool(jnp.any(jnp.isin(part["segment"], jnp.arange(40, 64))))
    s, ds = jax.jit(packed_normalised_distance)(part["t"], part["t_near"], part["t_far"], part["segment"], spec.step)
    assert bool(jnp.all(jnp.isfinite(s))) and bool(jnp.all(jnp.isfinite(ds)))
    n_part = float(part["normalised"])
    # the reference: the 40 rays' per-ray losses from the full render, by the O(S²) definition
    w, t, seg = (np.asarray(full[k], np.float64) for k in ("weights", "t", "segment"))
    near, far = np.asarray(full["t_near"], np.float64), np.asarray(full["t_far"], np.float64)
    per_ray = []
    for i in range(40):
        sel = seg == i
        length = max(far[i] - near[i], spec.step)
        per_ray.append(pairwise(w[sel][None], ((t[sel] - near[i]) / length)[None],
                                np.full((1, sel.sum()), spec.step / length))[0])
    assert n_part == pytest.approx(np.mean(per_ray), rel=1e-4)


def test_gradient_pulls_weights_together():
    """``∂L/∂w`` of two separated peaks is positive at the peaks: lowering them lowers the loss (fog removal)."""
    s = jnp.asarray([0.1, 0.2, 0.8, 0.9])
    seg = jnp.zeros(4, jnp.int32)
    first = jnp.arange(4) == 0
    grad = jax.jit(jax.grad(lambda w: packed_distortion(w, s, first, seg, 0.1, jnp.ones(1, bool))))(
        jnp.asarray([0.4, 0.0, 0.0, 0.4]))
    assert float(grad[0]) > 0 and float(grad[3]) > 0


def test_unknown_space_or_negative_weight_is_refused():
    assert distortion_space(OmegaConf.create({"distortion": 0.01})) == "normalised"
    assert distortion_space(OmegaConf.create({"distortion": 0.01, "distortion_space": "metric"})) == "metric"
    with pytest.raises(InputError, match="distortion_space"):
        distortion_space(OmegaConf.create({"distortion": 0.01, "distortion_space": "contracted"}))
    with pytest.raises(InputError, match="distortion must be >= 0"):
        distortion_space(OmegaConf.create({"distortion": -0.01}))


def test_ray_interval_gets_no_gradient():
    """``t_n, t_f`` are constants of the normalisation: the loss sends nothing back through the box intersection
    (to learnable poses), and a shift of every ``t_i`` with ``t_n`` changes nothing."""
    t = jnp.asarray([1.1, 1.3, 1.6, 1.9])
    seg = jnp.zeros(4, jnp.int32)
    first = jnp.arange(4) == 0
    w = jnp.asarray([0.2, 0.1, 0.3, 0.2])

    def loss(t, t_near, t_far):
        return normalised_loss(w, t, t_near, t_far, seg, first, 0.1, jnp.ones(1, bool))

    g_t, g_near, g_far = jax.jit(jax.grad(loss, argnums=(0, 1, 2)))(t, jnp.asarray([1.0]), jnp.asarray([2.0]))
    assert float(jnp.abs(g_near).max()) == 0.0 and float(jnp.abs(g_far).max()) == 0.0
    assert float(jnp.abs(g_t).max()) > 0 and float(jnp.sum(g_t)) == pytest.approx(0.0, abs=1e-6)  # shift-invariant
