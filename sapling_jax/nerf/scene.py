"""Building a model for a scene from the config: field spec, render spec and boxes (shared by the
trainer and by loading a trained run, so both make the same static shapes)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from omegaconf import OmegaConf

from .data import grid_cube
from .field import FieldSpec, field_spec_from_config
from .renderer import RenderSpec


@dataclass(frozen=True)
class SceneSetup:
    """Field and render specs of one scene; ``aabb`` (the sapling box, what is exported) and ``grid_box``
    (2, 3) in local coordinates; ``render.aabb`` is the marching box (``aabb`` or a box around it)."""

    field: FieldSpec
    render: RenderSpec
    aabb: np.ndarray
    grid_box: np.ndarray
    eval_budget: int = 262144

    def eval_render(self, budget: int | None = None) -> RenderSpec:
        """The render spec for inference (no gradients): a larger sample budget per chunk of rays."""
        r = self.render
        return RenderSpec(r.aabb, r.grid_box, r.n_steps, int(budget or self.eval_budget), r.background, r.near_min,
                          r.background_radius)


def scene_setup(nerf_cfg, aabb: np.ndarray, n_images: int) -> SceneSetup:
    """Specs from ``cfg.nerf`` for a sapling box ``aabb`` (local) and ``n_images`` training images.

    The hash grid's finest resolution is ``side / model.grid.finest_cell`` when ``finest_cell > 0``
    (instant-ngp scales ``N_max`` with the scene), else ``model.grid.max_resolution``.

    ``sampler.march_scale = s > 1`` marches (and grids) the box ``s`` times the sapling box about its centre:
    the forest and ground just outside the sapling box then have room of their own, instead of being painted
    as floaters on the faces where rays enter the sapling box (a direction-only background has no parallax).
    The exported box stays ``aabb``; ``n_steps`` counts over the marching box's diagonal."""
    aabb = np.asarray(aabb, np.float64)
    march = scale_box(aabb, float(nerf_cfg.sampler.get("march_scale", 1.0)))
    gbox = grid_cube(march, float(nerf_cfg.sampler.grid_margin))
    g = nerf_cfg.model.grid
    side = float(gbox[1, 0] - gbox[0, 0])
    n_max = int(np.ceil(side / float(g.finest_cell))) if float(g.finest_cell) > 0 else int(g.max_resolution)
    n_max = max(n_max, int(g.base_resolution) + 1)
    field = field_spec_from_config(nerf_cfg.model, n_images, n_max)
    s = nerf_cfg.sampler
    render = RenderSpec(tuple(map(tuple, march.tolist())), tuple(map(tuple, gbox.tolist())), int(s.n_steps),
                        int(s.sample_budget), str(nerf_cfg.model.background), float(s.near_min),
                        float(nerf_cfg.model.get("background_radius", 0.0)))
    return SceneSetup(field, render, aabb, gbox, int(s.eval_budget))


def scale_box(aabb: np.ndarray, scale: float) -> np.ndarray:
    """``aabb`` (2, 3) scaled by ``scale ≥ 1`` about its centre."""
    if scale < 1.0:
        raise ValueError(f"nerf.sampler.march_scale must be >= 1 (got {scale})")
    c, half = aabb.mean(0), 0.5 * (aabb[1] - aabb[0])
    return np.stack([c - scale * half, c + scale * half])


def shape_config(cfg) -> dict:
    """The parts of the config that fix the trained state's shapes and meaning (checkpoint fingerprint)."""
    c = OmegaConf.to_container(cfg.nerf, resolve=True)
    d = OmegaConf.to_container(cfg.data, resolve=True) if "data" in cfg else {}
    return {"model": c["model"], "sampler": c["sampler"], "occupancy": c["occupancy"],
            "data": {k: d.get(k) for k in ("downscale", "holdout_every", "white_background", "aabb", "box_scale")}}
