"""The radiance field: hash grid → density MLP (truncated exp) → colour MLP on SH view directions.

``σ(x) = trunc_exp(h_0(x))`` with ``h = MLP_σ(enc(x))`` and ``c(x, d) = sigmoid(MLP_c([h_{1:}, SH(d), e_i]))``
where ``e_i`` is the per-image appearance embedding (nerfacto; the mean embedding at evaluation) and,
optionally, ``c ← c · exp(ε_i)`` with a learned per-image log-exposure ``ε_i``. Points are given in
box-normalised coordinates ``x ∈ [0, 1]^3``.

``image_idx < 0`` selects the evaluation appearance (mean embedding, zero exposure). The per-image tables
may hold ``n_rows ≥ n_images`` rows (padding, never indexed, zero exposure) so that scenes with different
image counts share one shape; the mean embedding is over the first ``n_images``.

Scene-dependent constants can travel as the ``scene`` variable collection instead of the static spec
(:func:`shared_field`): the hash levels ``N_l`` and ``n_images`` (the dense levels stay static). The field's compiled
programs are then the same for every sapling of a preset.

The learned background (the forest behind the sapling) is ``c_bg = sigmoid(MLP([SH(u), enc_bg(u)]))`` of the
unit vector ``u`` from the box centre to where the ray meets a sphere of radius ``R_bg`` about it (NeRF++'s
inverted-sphere idea in its simplest form): with ``R_bg = ∞`` (``background_radius: 0``) ``u = d`` and the
background has no parallax, so the trees and ground a few metres away — seen from cameras 2.6 m apart — can
only be fitted by density inside the box (fog on its faces, above the crown). ``enc_bg`` is an optional small
hash grid over ``(u + 1)/2`` (``background_levels > 0``) for detail SH degree 4 cannot hold.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from .hash_encoding import HashGridSpec, encode, init_tables
from .sh import sh_encode


@jax.custom_vjp
def trunc_exp(x: jax.Array) -> jax.Array:
    """``exp(x)`` whose gradient is ``exp(min(x, 15))`` (instant-ngp's truncated exponential)."""
    return jnp.exp(x)


def _trunc_exp_fwd(x):
    return jnp.exp(x), x


def _trunc_exp_bwd(x, g):
    return (g * jnp.exp(jnp.minimum(x, 15.0)),)


trunc_exp.defvjp(_trunc_exp_fwd, _trunc_exp_bwd)


@dataclass(frozen=True)
class FieldSpec:
    """Static architecture of :class:`RadianceField` (all config keys under ``nerf.model``)."""

    grid: HashGridSpec = HashGridSpec()
    density_hidden: int = 64
    density_layers: int = 1
    geo_features: int = 15
    color_hidden: int = 64
    color_layers: int = 2
    sh_degree: int = 4
    n_images: int = 0
    appearance_dim: int = 32
    exposure: bool = False
    density_bias: float = -1.0
    learned_background: bool = False
    background_grid: HashGridSpec | None = None
    n_rows: int = 0  # rows of the per-image tables (>= n_images; 0 = n_images)

    @property
    def rows(self) -> int:
        return max(self.n_rows, self.n_images)


class RadianceField(nn.Module):
    """``(σ, rgb)`` of points ``x01 (B, 3)`` seen along unit ``dirs (B, 3)`` from images ``image_idx (B,)``."""

    spec: FieldSpec

    def setup(self) -> None:
        s = self.spec
        self.tables = self.param("hash_tables", lambda k: init_tables(k, s.grid))
        self.density_mlp = [nn.Dense(s.density_hidden, name=f"density_{i}") for i in range(s.density_layers)]
        self.density_out = nn.Dense(1 + s.geo_features, name="density_out")
        self.color_mlp = [nn.Dense(s.color_hidden, name=f"color_{i}") for i in range(s.color_layers)]
        self.color_out = nn.Dense(3, name="color_out")
        if s.appearance_dim > 0 and s.n_images > 0:
            # padding rows zero; the first n_images rows are those of an unpadded init (threefry is partitionable:
            # element i of a draw does not depend on the draw's size), and no init op depends on n_images' shape
            self.appearance = self.param("appearance", lambda k: jnp.where(
                jnp.arange(s.rows)[:, None] < s.n_images, nn.initializers.normal(0.01)(k, (s.rows, s.appearance_dim)),
                0.0))
        if s.exposure and s.n_images > 0:
            self.log_exposure = self.param("log_exposure", nn.initializers.zeros, (s.rows,))
        if s.learned_background:
            self.bg_hidden = nn.Dense(32, name="background_0")
            self.bg_out = nn.Dense(3, name="background_out")
            if s.background_grid is not None:
                self.bg_tables = self.param("background_tables", lambda k: init_tables(k, s.background_grid))

    def geometry(self, x01: jax.Array) -> tuple[jax.Array, jax.Array]:
        # coarse-to-fine: the trainer passes per-level weights as variables {"c2f": {"level_weights": (L,)}}
        lw = self.get_variable("c2f", "level_weights") if self.has_variable("c2f", "level_weights") else None
        levels = self.variables["scene"]["levels"] if self.has_variable("scene", "levels") else None
        h = encode(self.tables, x01, self.spec.grid, lw, levels)
        for layer in self.density_mlp:
            h = nn.relu(layer(h))
        h = self.density_out(h)
        return trunc_exp(h[..., 0] + self.spec.density_bias), h[..., 1:]

    def init_all(self, x01: jax.Array, dirs: jax.Array, image_idx: jax.Array):
        """Touches every sub-module so ``init(..., method=RadianceField.init_all)`` creates all params."""
        out = self(x01, dirs, image_idx)
        if self.spec.learned_background:
            out = (*out, self.background(dirs))
        return out

    def background(self, u: jax.Array) -> jax.Array:
        """Learned far-field colour at unit vectors ``u (B, 3)`` on the background sphere (the ray direction
        when the sphere is at infinity), (B, 3)."""
        h = [sh_encode(u, 4)]
        if self.spec.background_grid is not None:
            h.append(encode(self.bg_tables, 0.5 * (u + 1.0), self.spec.background_grid))
        return nn.sigmoid(self.bg_out(nn.relu(self.bg_hidden(jnp.concatenate(h, axis=-1)))))

    def density(self, x01: jax.Array) -> jax.Array:
        """``σ(x)``, (B,)."""
        return self.geometry(x01)[0]

    def __call__(self, x01: jax.Array, dirs: jax.Array, image_idx: jax.Array) -> tuple[jax.Array, jax.Array]:
        s = self.spec
        sigma, geo = self.geometry(x01)
        h = [geo, sh_encode(dirs, s.sh_degree)]
        valid = image_idx >= 0
        safe_idx = jnp.clip(image_idx, 0, max(s.rows - 1, 0))
        if s.appearance_dim > 0 and s.n_images > 0:
            emb = jnp.where(valid[:, None], self.appearance[safe_idx], self._mean_appearance())
            h.append(emb)
        h = jnp.concatenate(h, axis=-1)
        for layer in self.color_mlp:
            h = nn.relu(layer(h))
        rgb = nn.sigmoid(self.color_out(h))
        if s.exposure and s.n_images > 0:
            rgb = rgb * jnp.exp(jnp.where(valid, self.log_exposure[safe_idx], 0.0))[:, None]
        return sigma, rgb

    def _mean_appearance(self) -> jax.Array:
        """Mean embedding of the real images (the first ``n_images`` rows; one masked form for every ``n_images``,
        so no op's shape depends on it)."""
        n = self.variables["scene"]["n_images"] if self.has_variable("scene", "n_images") else self.spec.n_images
        real = jnp.arange(self.spec.rows)[:, None] < n
        return jnp.sum(jnp.where(real, self.appearance, 0.0), axis=0) / n


def shared_field(model: RadianceField) -> tuple[RadianceField, dict]:
    """``(model', scene)``: ``model'`` applied to ``{**params, "scene": scene}`` computes what ``model`` computes
    on ``params``, but its static spec keeps no scene constant (no ``N_max``, table rows for ``n_images``), so
    saplings of one preset with the same table rows share every compiled program of it."""
    if not isinstance(model, RadianceField):  # another field (tests' analytic ones): nothing to move
        return model, {}
    s = model.spec
    scene = {"levels": s.grid.levels(), "n_images": np.int32(s.n_images)}
    spec = dataclasses.replace(s, grid=s.grid.shared(), n_images=s.rows, n_rows=s.rows)
    return RadianceField(spec), {"scene": scene}


def init_field(key: jax.Array, spec: FieldSpec) -> tuple[RadianceField, dict]:
    """The module and its freshly initialised parameters."""
    model = RadianceField(spec)
    x = jnp.full((1, 3), 0.5)
    d = jnp.array([[0.0, 0.0, 1.0]])
    return model, model.init(key, x, d, jnp.zeros((1,), jnp.int32), method=RadianceField.init_all)


def table_rows(n_images: int, bucket: int) -> int:
    """``n_images`` rounded up to a multiple of ``bucket`` (≤ 1: no padding)."""
    return n_images if bucket <= 1 else -(-n_images // bucket) * bucket


def field_spec_from_config(model_cfg, n_images: int, grid_max_resolution: int | None = None) -> FieldSpec:
    """:class:`FieldSpec` from the ``nerf.model`` config (``max_resolution`` may be scaled to the scene;
    ``image_bucket`` pads the per-image tables to a multiple of it; absent in older runs: no padding)."""
    g = model_cfg.grid
    grid = HashGridSpec(int(g.n_levels), int(g.n_features), int(g.log2_table), int(g.base_resolution),
                        int(grid_max_resolution or g.max_resolution))
    bg_levels = int(model_cfg.get("background_levels", 0))
    bg_grid = HashGridSpec(bg_levels, 2, int(model_cfg.get("background_log2_table", 14)), 4,
                           int(model_cfg.get("background_resolution", 256))) if bg_levels > 0 else None
    return FieldSpec(grid, int(model_cfg.density_hidden), int(model_cfg.density_layers),
                     int(model_cfg.geo_features), int(model_cfg.color_hidden), int(model_cfg.color_layers),
                     int(model_cfg.sh_degree), int(n_images), int(model_cfg.appearance_dim),
                     bool(model_cfg.exposure), float(model_cfg.density_bias),
                     str(model_cfg.background) == "learned", bg_grid,
                     table_rows(int(n_images), int(model_cfg.get("image_bucket", 1))))
