"""Background and floater removal by visibility (``nerf.visibility``) on analytic depth maps of a sphere in a box:
the background painted on the box's far faces and a floater in front of one view are removed, the sphere kept.
Ground truth is analytic (ray–sphere and ray–box intersections)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sapling_jax.nerf.consistency import DepthMap
from sapling_jax.nerf.export import fuse_depth_maps
from sapling_jax.nerf.rays import pixel_directions
from sapling_jax.nerf.visibility import box_exit_gap, see_through_fraction
from tests.conftest import look_at
from tests.test_nerf_export_fusion import CAM, R_SPHERE, sphere_depth

BOX = np.array([[-0.8, -0.8, -3.0], [0.8, 0.8, 3.0]])  # tall: every ray of the ring leaves it through a side


def box_exit(T: np.ndarray) -> np.ndarray:
    """Ray distance from the camera to where each pixel's ray leaves ``BOX`` (slab method), (H, W): the views
    look at the box's sides, so the background is painted on them."""
    d = pixel_directions(CAM).astype(np.float64) @ T[:3, :3].T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t_lo, t_hi = (BOX[0] - T[:3, 3]) / d, (BOX[1] - T[:3, 3]) / d
    return np.min(np.maximum(t_lo, t_hi), axis=1).reshape(CAM.height, CAM.width)


@pytest.fixture(scope="module")
def views() -> list[DepthMap]:
    """12 views on a 1.5 m ring; where a ray misses the sphere the field painted the background on the box's
    far face (opaque, at the ray's exit): what a direction-only background leaves in the box."""
    out = []
    for i in range(12):
        a, el = 2 * np.pi * i / 12, 0.3 * (-1) ** i
        T = look_at(1.5 * np.array([np.cos(a) * np.cos(el), np.sin(a) * np.cos(el), np.sin(el)]))
        sphere = sphere_depth(T)
        depth = np.where(np.isfinite(sphere), sphere, box_exit(T) - 0.005)
        out.append(DepthMap(CAM, T, 1, depth, np.ones_like(depth, np.float32)))
    return out


def colours(maps):
    return [np.full((v.depth.size, 3), 0.5, np.float32) for v in maps]


def on_sphere(xyz: np.ndarray) -> np.ndarray:
    return np.abs(np.linalg.norm(xyz, axis=1) - R_SPHERE) < 1e-6


def test_exit_gap_is_the_ray_length_left_in_the_box():
    origins = np.array([[-2.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.6, 0.0, 0.0]])
    points = np.array([[0.0, 0.0, 0.0], [0.3, 0.4, 0.0], [0.3, 0.0, 0.3], [0.6, 0.0, -0.6]])
    # along +x from x=-2: exit at x=0.8 → 0.8; from the centre along (0.6, 0.8, 0): leaves y=0.8 at t=1 → 1 − 0.5;
    # along (1, 0, 1)/√2 it leaves at the side x=0.8: (0.8 − 0.3)·√2, but through a top at z = 0.4 it is no
    # background (checked below); straight down it ends in the ground
    gap = box_exit_gap(points, origins, BOX)
    np.testing.assert_allclose(gap[:3], [0.8, 0.5, 0.5 * np.sqrt(2)], atol=1e-12)
    assert gap[3] == np.inf
    low_top = np.array([[-0.8, -0.8, -0.8], [0.8, 0.8, 0.4]])
    assert box_exit_gap(points[2:3], origins[2:3], low_top)[0] == np.inf
    p, o = np.array([[0.0, 0.1, -0.2]]), np.zeros((1, 3))  # along (0, 1, −2)/√5
    assert box_exit_gap(p, o, BOX)[0] == pytest.approx(0.7 * np.sqrt(5))  # the side y = 0.8 at z = −1.6
    assert box_exit_gap(p, o, low_top)[0] == np.inf  # the bottom z = −0.8 first (at y = 0.4): the ground
    assert box_exit_gap(np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 0.0, 0.0]]), BOX)[0] == pytest.approx(-0.2)


def test_background_on_the_far_faces_is_removed_and_the_sphere_kept(views):
    plain = fuse_depth_maps(views, colours(views), BOX, 0.5)
    assert (~on_sphere(plain.xyz)).sum() > 1000  # the painted background is in the unfiltered cloud
    fused = fuse_depth_maps(views, colours(views), BOX, 0.5, march_box=BOX, min_exit_gap=0.05)
    assert on_sphere(fused.xyz).all()  # nothing but the sphere
    assert len(fused) == on_sphere(plain.xyz).sum()  # and all of it: the sphere is > 0.4 m from every exit


def test_a_floater_most_views_look_past_is_removed(views):
    """View 0 sees an opaque 6×6 pixel blob 0.9 m in front of it (0.6 m from the centre, far from the box faces);
    the other views observing it look past it to the sphere or the box face: ``ρ ≈ 1`` there, 0 on the sphere."""
    v = views[0]
    depth = v.depth.copy()
    depth[12:18, 17:23] = 0.9
    maps = [DepthMap(v.camera, v.T_local_cam, 1, depth, v.acc), *views[1:]]
    gap_only = fuse_depth_maps(maps, colours(maps), BOX, 0.5, march_box=BOX, min_exit_gap=0.05)
    assert (~on_sphere(gap_only.xyz)).sum() == 36  # the floater is no background: the exit test keeps it
    rho, observing = see_through_fraction(gap_only.xyz, maps, tol=0.01)
    floater = ~on_sphere(gap_only.xyz)
    assert np.all(rho[floater] >= 0.7) and np.all(observing[floater] >= 5)
    assert np.all(rho[~floater] == 0.0)  # an opaque surface: every view observing it stops there
    fused = fuse_depth_maps(maps, colours(maps), BOX, 0.5, march_box=BOX, min_exit_gap=0.05, max_see_through=0.5)
    assert on_sphere(fused.xyz).all()
    assert len(fused) == on_sphere(gap_only.xyz).sum()


@pytest.mark.parametrize("override", [{"background_exit_gap": -1.0}, {"floaters_above_eps": -0.05},
                                      {"sapling_component": {"eps": -0.05}}, {"sapling_component": {"radius": 0.1}},
                                      {"multiview": {"max_see_through": 0.0}}, {"multiview": {"max_see_through": 1.5}}])
def test_bad_filter_settings_are_refused_before_any_work(override):
    from omegaconf import OmegaConf

    from experiments.export import check_settings
    from sapling_jax.io import InputError

    base = OmegaConf.load(Path(__file__).resolve().parents[1] / "configs/export.yaml")
    check_settings(base)  # the shipped defaults pass
    with pytest.raises(InputError, match=next(iter(override)).split(".")[0]):
        check_settings(OmegaConf.merge(base, override))
