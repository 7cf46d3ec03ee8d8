"""Floater removal by multi-view depth consistency, on analytic depth maps of a sphere; the marching box;
thin-branch coverage. Ground truth is analytic (ray–sphere intersections, hand-made skeletons)."""

from __future__ import annotations

import numpy as np
import pytest
from omegaconf import OmegaConf

from sapling_jax.eval.branch_coverage import branch_coverage
from sapling_jax.io import CameraModel
from sapling_jax.nerf.consistency import DepthMap, project
from sapling_jax.nerf.export import fuse_depth_maps
from sapling_jax.nerf.rays import pixel_directions
from sapling_jax.nerf.scene import scale_box, scene_setup
from tests.conftest import look_at

R_SPHERE = 0.3
CAM = CameraModel(40, 30, 36.0, 36.0, 20.3, 14.8, "OPENCV", np.array([-0.05, 0.01, 0.001, -0.001]))


def sphere_depth(T: np.ndarray) -> np.ndarray:
    """Ray distance to the sphere ``|x| = R_SPHERE`` for every pixel (``inf`` where the ray misses), (H, W)."""
    d = pixel_directions(CAM).astype(np.float64) @ T[:3, :3].T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    o = T[:3, 3]
    b = d @ o
    disc = b * b - (o @ o - R_SPHERE**2)
    t = np.where(disc > 0, -b - np.sqrt(np.maximum(disc, 0.0)), np.inf)
    return t.reshape(CAM.height, CAM.width)


@pytest.fixture(scope="module")
def views() -> list[DepthMap]:
    out = []
    for i in range(12):
        a, el = 2 * np.pi * i / 12, 0.3 * (-1) ** i
        T = look_at(1.5 * np.array([np.cos(a) * np.cos(el), np.sin(a) * np.cos(el), np.sin(el)]))
        depth = sphere_depth(T)
        out.append(DepthMap(CAM, T, 1, depth, np.isfinite(depth).astype(np.float32)))
    return out


def with_floater(views: list[DepthMap]) -> list[DepthMap]:
    """View 0 sees an opaque blob 0.6 m in front of it over a 6×6 pixel patch at the image centre."""
    v = views[0]
    depth, acc = v.depth.copy(), v.acc.copy()
    depth[12:18, 17:23], acc[12:18, 17:23] = 0.6, 1.0
    return [DepthMap(v.camera, v.T_local_cam, 1, depth, acc), *views[1:]]


def colours(views):
    return [np.full((v.depth.size, 3), 0.5, np.float32) for v in views]


def test_projection_inverts_the_pixel_rays(views):
    v = views[3]
    d = pixel_directions(CAM).astype(np.float64)
    p = d * 0.8 @ v.T_local_cam[:3, :3].T + v.T_local_cam[:3, 3]
    uv, z = project(p, CAM, v.T_local_cam)
    u, w = np.meshgrid(np.arange(CAM.width) + 0.5, np.arange(CAM.height) + 0.5)
    np.testing.assert_allclose(uv, np.stack([u.ravel(), w.ravel()], 1), atol=1e-4)
    np.testing.assert_allclose(z, 0.8)


def test_multi_view_check_removes_the_floater_and_keeps_the_sphere(views):
    aabb = np.array([[-1.0] * 3, [1.0] * 3])
    maps = with_floater(views)
    plain = fuse_depth_maps(maps, colours(maps), aabb, 0.5)
    r_plain = np.linalg.norm(plain.xyz, axis=1)
    assert (np.abs(r_plain - R_SPHERE) > 0.1).sum() == 36  # the floater is in the unchecked cloud

    fused = fuse_depth_maps(maps, colours(maps), aabb, 0.5, min_views=2, tol=0.01)
    r = np.linalg.norm(fused.xyz, axis=1)
    assert np.abs(r - R_SPHERE).max() < 1e-6  # every kept point on the true surface, no floater
    on_sphere = np.abs(r_plain - R_SPHERE) < 1e-6
    assert len(fused) >= 0.9 * on_sphere.sum()  # the surface seen by >= 3 views survives


def test_a_view_with_wrong_depths_adds_nothing(views):
    aabb = np.array([[-1.0] * 3, [1.0] * 3])
    maps = [DepthMap(v.camera, v.T_local_cam, 1, v.depth * (0.85 if j == 5 else 1.0), v.acc)
            for j, v in enumerate(views)]  # view 5 stops 15 % short: its points float 7-18 cm before the sphere
    fused = fuse_depth_maps(maps, colours(maps), aabb, 0.5, min_views=2, tol=0.01, window=0)
    r = np.linalg.norm(fused.xyz, axis=1)
    assert np.abs(r - R_SPHERE).max() < 1e-6
    assert len(fused) > 0.8 * sum(np.isfinite(v.depth).sum() for v in views[:5] + views[6:])


def test_march_scale_grows_the_marching_box_not_the_exported_one():
    cfg = OmegaConf.load("configs/nerf/cpu.yaml")
    base = OmegaConf.merge(OmegaConf.load("configs/nerf/default.yaml"), cfg)
    aabb = np.array([[-0.2, -0.3, 0.0], [0.4, 0.3, 1.0]])
    base.sampler.march_scale = 2.0
    s = scene_setup(base, aabb, 4)
    np.testing.assert_allclose(s.aabb, aabb)
    np.testing.assert_allclose(np.asarray(s.render.aabb), [[-0.5, -0.6, -0.5], [0.7, 0.6, 1.5]])
    assert np.all(s.grid_box[0] <= np.asarray(s.render.aabb)[0]) and np.all(s.grid_box[1] >= s.render.aabb[1])
    with pytest.raises(ValueError, match="march_scale"):
        scale_box(aabb, 0.5)


def test_branch_coverage_is_the_covered_fraction_of_thin_length():
    nodes = np.array([[0, 0, 0], [0, 0, 0.5], [0.4, 0, 0.5], [0, 0.3, 0.5]], float)
    edges = [[0, 1], [1, 2], [1, 3]]
    radius = [0.02, 0.004, 0.003, 0.003]  # the stem (0-1) is thick; 1-2 (0.4 m) and 1-3 (0.3 m) are thin
    along = np.linspace(0, 0.2, 200)  # points on the first half of edge 1-2, 5 mm off its axis
    cloud = np.stack([along, np.full_like(along, 0.005), np.full_like(along, 0.5)], 1)
    res = branch_coverage(cloud, nodes, edges, radius, r_max=0.005, tol=0.01, spacing=0.001)
    assert res["thin_length_m"] == pytest.approx(0.7)
    # covered: 0.2 m of 1-2, plus what lies within 1 cm of the cloud's ends (√(1² − ½²) cm past x = 0.2 on 1-2,
    # 0.5 + √(1² − ½²) cm of 1-3 near the fork)
    reach = np.sqrt(0.01**2 - 0.005**2)
    assert res["coverage"] == pytest.approx((0.2 + reach + 0.005 + reach) / 0.7, abs=0.003)
    assert branch_coverage(np.zeros((0, 3)), nodes, edges, radius)["coverage"] == 0.0
    with pytest.raises(ValueError, match="no edge"):
        branch_coverage(cloud, nodes, edges, radius, r_max=0.001)


def test_pieces_floating_above_the_crown_are_dropped_not_those_beside_it():
    from sapling_jax.io import Cloud
    from sapling_jax.nerf.export import drop_floaters_above

    rng = np.random.default_rng(0)
    stem = np.column_stack([rng.normal(0, 0.003, 400), rng.normal(0, 0.003, 400), rng.uniform(0, 0.8, 400)])
    sheet = np.column_stack([rng.uniform(-0.3, 0.3, (300, 2)), rng.uniform(0.95, 0.97, 300)])  # on the box top
    twig = np.column_stack([np.full(30, 0.2), np.zeros(30), np.linspace(0.5, 0.9, 30)])  # apart, reaching above
    cloud = Cloud(np.concatenate([stem, sheet, twig]))
    kept = drop_floaters_above(cloud, eps=0.03).xyz
    assert len(kept) == len(stem) + len(twig)
    assert kept[:, 2].max() == pytest.approx(0.9)  # the height is the twig's, not the sheet's 0.97
    assert len(drop_floaters_above(cloud, eps=0.0)) == len(cloud)


def test_the_leaders_tip_above_a_gap_is_kept_and_fog_reaching_the_box_top_is_not():
    """A tip piece starting 4 cm above the crown's top is kept with ``gap = 5 cm``; a fog piece starting as low
    reaches the box top (0.98) and is dropped with ``box_top``; without them the old rule drops both."""
    from sapling_jax.io import Cloud
    from sapling_jax.nerf.export import drop_floaters_above

    rng = np.random.default_rng(1)
    stem = np.column_stack([rng.normal(0, 0.003, 2000), rng.normal(0, 0.003, 2000), rng.uniform(0, 0.7, 2000)])
    tip = np.column_stack([np.zeros(20), np.zeros(20), np.linspace(0.74, 0.84, 20)])  # 4 cm above the top
    fog = np.stack(np.meshgrid(*[np.arange(0.2, 0.41, 0.02)] * 2, np.arange(0.74, 0.981, 0.02)), -1).reshape(-1, 3)
    cloud = Cloud(np.concatenate([stem, tip, fog]))  # the fog: a 2 cm lattice up to the box top
    assert len(drop_floaters_above(cloud, eps=0.03).xyz) == len(stem)
    kept = drop_floaters_above(cloud, eps=0.03, gap=0.05, box_top=0.98).xyz
    assert len(kept) == len(stem) + len(tip)
    assert kept[:, 2].max() == pytest.approx(0.84)
    assert len(drop_floaters_above(cloud, eps=0.03, gap=0.05).xyz) == len(cloud)  # no box: the fog stays


def test_blobs_beside_the_sapling_are_dropped_its_crown_pieces_and_ground_kept():
    """A stem at the box centre with its crown in pieces 4 cm apart, on a ground plane, with a blob of density
    0.5 m beside it and a ground-level blob 0.3 m away (the demo's background blobs): ``keep_sapling`` keeps
    stem, crown pieces and ground, drops both blobs; with its own ground (no LiDAR) as with a flat grid."""
    from sapling_jax.geometry.ground import GroundGrid
    from sapling_jax.io import Cloud
    from sapling_jax.nerf.export import keep_sapling

    rng = np.random.default_rng(2)
    ground = np.column_stack([rng.uniform(-0.8, 0.8, (4000, 2)), rng.normal(0.0, 0.002, 4000)])
    stem = np.column_stack([rng.normal(0.02, 0.003, 600), rng.normal(-0.01, 0.003, 600), rng.uniform(0.0, 0.6, 600)])
    pieces = [c + rng.normal(0, 0.004, (80, 3)) for c in ([0.02, -0.01, 0.64], [0.02, 0.03, 0.66], [0.02, 0.07, 0.68])]
    blob = rng.normal([0.5, 0.3, 0.4], 0.05, (500, 3))
    low_blob = np.column_stack([rng.normal(-0.3, 0.03, (300, 2)), rng.uniform(0.0, 0.15, 300)])
    sapling = np.concatenate([ground, stem, *pieces])
    cloud = Cloud(np.concatenate([sapling, blob, low_blob]))
    flat = GroundGrid(np.array([-1.0, -1.0]), 0.25, np.zeros((8, 8)))
    for grid in (flat, None):
        kept = keep_sapling(cloud, np.zeros(2), eps=0.05, axis_radius=0.1, ground=grid, band=0.03).xyz
        z_kept = kept[kept[:, 2] > 0.03]
        assert len(z_kept) == np.sum(sapling[:, 2] > 0.03)  # stem and every crown piece
        assert np.linalg.norm(z_kept[:, :2] - [0.02, 0.02], axis=1).max() < 0.12  # no blob point above the band
        assert np.sum(kept[:, 2] <= 0.03) >= len(ground)  # the ground band is kept whole
    assert len(keep_sapling(cloud, np.zeros(2), eps=0.0)) == len(cloud)
    far = keep_sapling(cloud, np.array([5.0, 5.0]), eps=0.05, ground=flat).xyz  # no component near the axis:
    assert len(far) < len(cloud) and len(far[far[:, 2] > 0.03]) > 0  # the nearest one is kept


def test_a_stem_short_of_the_ground_is_the_sapling_not_a_floater_above_the_ground():
    """The field leaves the stem's first 10 cm empty (demo s02-08 at 541 CPU steps): the ground plane is then
    the largest component and the whole sapling (stem and crown, 4800 of 25 000 points) lay "above" it. With
    the stem found at the box centre (``stem_base``) the sapling is kept and a sheet above its crown still
    dropped; by the largest component alone (the old rule) the sapling went with the sheet."""
    from sapling_jax.geometry.ground import GroundGrid, stem_base
    from sapling_jax.io import Cloud
    from sapling_jax.nerf.export import drop_floaters_above

    rng = np.random.default_rng(3)
    ground = np.column_stack([rng.uniform(-0.8, 0.8, (6000, 2)), rng.normal(0.0, 0.002, 6000)])
    stem = np.column_stack([rng.normal(0.01, 0.003, 800), rng.normal(0.0, 0.003, 800), rng.uniform(0.1, 1.0, 800)])
    crown = rng.uniform([-0.1, -0.1, 0.85], [0.15, 0.1, 0.95], (1200, 3))
    sheet = np.column_stack([rng.uniform(-0.3, 0.3, (300, 2)), rng.uniform(1.25, 1.27, 300)])
    cloud = Cloud(np.concatenate([ground, stem, crown, sheet]))
    flat = GroundGrid(np.array([-1.0, -1.0]), 0.25, np.zeros((8, 8)))
    for grid in (flat, None):
        base = stem_base(cloud.xyz, np.zeros(2), 0.1, grid, 0.08)
        assert base is not None and 0.08 < cloud.xyz[base, 2] < 0.12  # the stem's lowest point
        kept = drop_floaters_above(cloud, eps=0.05, stem=base).xyz
        assert len(kept) == len(ground) + len(stem) + len(crown)
        assert kept[:, 2].max() == pytest.approx(np.concatenate([stem, crown])[:, 2].max())
    assert len(drop_floaters_above(cloud, eps=0.05).xyz) == len(ground)  # the old rule: only the ground left
    assert stem_base(cloud.xyz, np.array([5.0, 5.0]), 0.1, flat, 0.08) is None
