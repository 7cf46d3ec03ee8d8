"""Posed image sets: nerfstudio transforms.json (OpenGL ↔ OpenCV), LLFF poses_bounds.npy, COLMAP models."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from sapling_jax.geometry import make_T, quat_wxyz_to_R, quat_xyzw_to_R, se3_exp, se3_inverse
from sapling_jax.io import (
    CameraModel,
    Frames,
    InputError,
    read_colmap_cameras_bin,
    read_colmap_model,
    read_colmap_points3D_bin,
    read_llff,
    read_transforms_json,
    write_image,
    write_transforms_json,
)

try:
    from tests.conftest import real_path
except ImportError:
    from conftest import real_path

FLIP = np.diag([1.0, -1.0, -1.0, 1.0])


def _frames(tmp_path, n=4, seed=0):
    rng = np.random.default_rng(seed)
    paths, masks = [], []
    for i in range(n):
        paths.append(write_image(tmp_path / "images" / f"{i}.png", np.full((6, 8, 3), i / n)))
        masks.append(write_image(tmp_path / "masks" / f"{i}.png", np.ones((6, 8))))
    a = CameraModel(8, 6, 7.5, 7.25, 4.1, 2.9, "OPENCV", [0.01, -0.02, 0.001, 0.002, 0.003])
    b = CameraModel(8, 6, 9.0, 9.5, 3.9, 3.1, "OPENCV_FISHEYE", [0.1, 0.01, 0.001, 0.0001])
    cams = [a, a, b, CameraModel(8, 6, 7.0, 7.0, 4.0, 3.0)]
    return Frames(paths, cams[:n], se3_exp(rng.normal(size=(n, 6))), 1_700_000_000_000_000_001 + np.arange(n),
                  [600_000.0, 5_700_000.0, 80.0], "M1", [[-1, -1, 0], [1, 1, 2]], masks, 32630,
                  make_T(np.eye(3), [600_000.0, 5_700_000.0, 80.0]), {"sapling_id": 3, "aabb_scale": 4})


def _same_camera(a: CameraModel, b: CameraModel):
    assert (a.width, a.height, a.model) == (b.width, b.height, b.model)
    np.testing.assert_array_equal([a.fx, a.fy, a.cx, a.cy], [b.fx, b.fy, b.cx, b.cy])
    np.testing.assert_array_equal(a.dist, b.dist)


def test_transforms_round_trip(tmp_path):
    f = _frames(tmp_path)
    p = write_transforms_json(tmp_path / "transforms.json", f)
    g = read_transforms_json(p)
    np.testing.assert_allclose(g.T_frame_cam, f.T_frame_cam, atol=1e-15)
    np.testing.assert_array_equal(g.t_ns, f.t_ns)
    for a, b in zip(g.cameras, f.cameras, strict=True):
        _same_camera(a, b)
    assert [q.resolve() for q in g.image_paths] == [q.resolve() for q in f.image_paths]
    assert [q.resolve() for q in g.mask_paths] == [q.resolve() for q in f.mask_paths]
    np.testing.assert_array_equal(g.offset, f.offset)
    np.testing.assert_array_equal(g.aabb, f.aabb)
    np.testing.assert_array_equal(g.T_E_frame, f.T_E_frame)
    assert (g.frame, g.epsg, g.meta["sapling_id"], g.meta["aabb_scale"]) == ("M1", 32630, 3, 4)
    # on disk: OpenGL (y up, looking along −z), paths relative to the file, per-frame intrinsics overrides
    raw = json.loads(p.read_text())
    np.testing.assert_allclose(np.asarray(raw["frames"][1]["transform_matrix"]), f.T_frame_cam[1] @ FLIP)
    assert raw["frames"][0]["file_path"] == "images/0.png" and raw["frames"][0]["mask_path"] == "masks/0.png"
    assert "fl_x" not in raw["frames"][1] and raw["frames"][2]["camera_model"] == "OPENCV_FISHEYE"
    assert raw["frames"][3]["k1"] == 0.0  # the pinhole frame zeroes the global distortion
    assert raw["frames"][0]["time_ns"] == 1_700_000_000_000_000_001


def test_missing_images_are_named(tmp_path):
    f = _frames(tmp_path)
    p = write_transforms_json(tmp_path / "transforms.json", f)
    (tmp_path / "images" / "1.png").unlink()
    (tmp_path / "masks" / "3.png").unlink()
    with pytest.raises(InputError, match=r"2 image/mask file\(s\) missing: .*images/1\.png, .*masks/3\.png"):
        read_transforms_json(p)
    assert len(read_transforms_json(p, check_images=False)) == 4


def test_nerf_synthetic_camera_angle_without_size(tmp_path):
    write_image(tmp_path / "r_0.png", np.zeros((20, 30, 4)))
    T_gl = np.eye(4)
    T_gl[:3, 3] = [0, 0, 4]  # OpenGL camera at z = 4 looking along −z, i.e. at the origin
    frame = {"file_path": "./r_0", "transform_matrix": T_gl.tolist()}  # Blender files omit ".png"
    (tmp_path / "transforms.json").write_text(json.dumps({"camera_angle_x": 0.6911112070083618, "frames": [frame]}))
    f = read_transforms_json(tmp_path / "transforms.json")
    assert f.image_paths[0] == tmp_path / "r_0.png"
    cam = f.cameras[0]
    assert (cam.width, cam.height, cam.cx, cam.cy, cam.model) == (30, 20, 15, 10, "PINHOLE")
    assert cam.fx == pytest.approx(0.5 * 30 / np.tan(0.5 * 0.6911112070083618)) and cam.fy == cam.fx
    forward = f.T_frame_cam[0, :3, 2]  # OpenCV +z
    np.testing.assert_allclose(forward, [0, 0, -1])
    np.testing.assert_allclose(f.T_frame_cam[0, :3, 1], [0, -1, 0])  # OpenCV y is down


BAD_JSON = {
    "syntax": ('{"frames": [}', "invalid JSON", 1),
    "no frames": ('{"fl_x": 1}', "non-empty 'frames'", None),
    "matrix shape": ('{"fl_x": 1, "w": 2, "h": 2, "frames": [{"file_path": "a.png", "transform_matrix": [[1, 0]]}]}',
                     "transform_matrix", None),
    "NaN": ('{"fl_x": NaN, "w": 2, "h": 2, "frames": [{"file_path": "a.png", "transform_matrix": '
            '[[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}', "fl_x", None),
    "not rotation": ('{"fl_x": 1, "w": 2, "h": 2, "frames": [{"file_path": "a.png", "transform_matrix": '
                     '[[2,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}', "orthonormal", None),
    "model": ('{"fl_x": 1, "w": 2, "h": 2, "camera_model": "EQUIRECTANGULAR", "frames": [{"file_path": "a.png", '
              '"transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}', "camera_model", None),
}


@pytest.mark.parametrize("case", sorted(BAD_JSON))
def test_transforms_malformed(tmp_path, case):
    text, match, line = BAD_JSON[case]
    p = tmp_path / "transforms.json"
    p.write_text(text)
    with pytest.raises(InputError, match=match) as e:
        read_transforms_json(p, check_images=False)
    assert e.value.path == str(p) and e.value.line == line


@pytest.mark.real
def test_real_fruit_nerf_against_raw_json():
    path = real_path("fruit_nerf", "transforms.json")
    raw = json.loads(path.read_text())
    f = read_transforms_json(path)
    assert len(f) == len(raw["frames"]) == 81
    T_gl = np.asarray([fr["transform_matrix"] for fr in raw["frames"]])
    # OpenCV = OpenGL with the camera's y and z axes negated; position unchanged
    np.testing.assert_array_equal(f.T_frame_cam[:, :3, 0], T_gl[:, :3, 0])
    np.testing.assert_array_equal(f.T_frame_cam[:, :3, 1], -T_gl[:, :3, 1])
    np.testing.assert_array_equal(f.T_frame_cam[:, :3, 2], -T_gl[:, :3, 2])
    np.testing.assert_array_equal(f.T_frame_cam[:, :3, 3], T_gl[:, :3, 3])
    cam = f.cameras[0]
    assert (cam.width, cam.height, cam.model) == (605, 806, "OPENCV")
    assert (cam.fx, cam.fy, cam.cx, cam.cy) == (raw["fl_x"], raw["fl_y"], raw["cx"], raw["cy"])
    np.testing.assert_array_equal(cam.dist, [raw["k1"], raw["k2"], raw["p1"], raw["p2"]])  # OpenCV order
    assert f.image_paths[0] == path.parent / raw["frames"][0]["file_path"]
    # the cameras look at the object: the point closest to all optical axes lies in front of every camera
    c, z = f.T_frame_cam[:, :3, 3], f.T_frame_cam[:, :3, 2]
    P = np.eye(3) - z[:, :, None] * z[:, None, :]
    centre = np.linalg.solve(P.sum(0), np.einsum("nij,nj->i", P, c))
    to_centre = (centre - c) / np.linalg.norm(centre - c, axis=1, keepdims=True)
    cos = np.sum(to_centre * z, axis=1)
    assert cos.min() > np.cos(np.radians(30)) and np.median(cos) > np.cos(np.radians(10))


@pytest.mark.real
def test_real_fruit_nerf_round_trip(tmp_path):
    path = real_path("fruit_nerf", "transforms.json")
    f = read_transforms_json(path)
    g = read_transforms_json(write_transforms_json(tmp_path / "t.json", f), check_images=False)
    np.testing.assert_allclose(g.T_frame_cam, f.T_frame_cam, atol=1e-15)
    assert [p.resolve() for p in g.image_paths] == [p.resolve() for p in f.image_paths]
    assert g.meta["frame_extras"][0]["sharpness"] == f.meta["frame_extras"][0]["sharpness"]


# --- LLFF ----------------------------------------------------------------------------------------------------

def test_llff_axes_convention(tmp_path):
    # one camera at (1, 2, 3) looking along world +x with image "down" = world −z: LLFF columns [down, right, back]
    down, fwd = np.array([0, 0, -1.0]), np.array([1.0, 0, 0])
    right = np.cross(down, fwd)  # OpenCV: x = y × z
    P = np.stack([down, right, -fwd, [1, 2, 3], [60, 80, 50]], axis=1)
    np.save(tmp_path / "poses_bounds.npy", np.concatenate([P.reshape(-1), [0.5, 9.0]])[None])
    write_image(tmp_path / "images_4" / "a.png", np.zeros((15, 20, 3)))
    f = read_llff(tmp_path)
    np.testing.assert_allclose(f.T_frame_cam[0, :3, :3], np.stack([right, down, fwd], axis=1))
    np.testing.assert_allclose(f.T_frame_cam[0, :3, 3], [1, 2, 3])
    cam = f.cameras[0]
    assert (cam.width, cam.height, cam.fx, cam.cx, cam.cy) == (20, 15, 12.5, 10, 7.5)  # 50 px · 20/80
    np.testing.assert_array_equal(f.meta["bounds"], [[0.5, 9.0]])
    write_image(tmp_path / "images_4" / "b.png", np.zeros((15, 20, 3)))
    with pytest.raises(InputError, match="2 images for 1 poses"):
        read_llff(tmp_path)


@pytest.mark.real
def test_real_llff_fern_agrees_with_its_colmap_model():
    root = real_path("llff_fern")
    f = read_llff(root)
    assert len(f) == 20 and f.image_paths[0].name == "IMG_4026.png"
    points, tracks = read_colmap_points3D_bin(root / "sparse" / "0" / "points3D.bin")
    # LLFF's near/far are the 0.1 / 99.9 percentiles of the depths of each image's COLMAP points: recomputing
    # them from our OpenCV poses (image id k + 1 ↔ k-th name) reproduces them — axes, sign and frame all agree
    for k in range(len(f)):
        seen = np.array([k + 1 in t for t in tracks])
        depth = ((points.xyz[seen] - f.T_frame_cam[k, :3, 3]) @ f.T_frame_cam[k, :3, :3])[:, 2]
        assert depth.min() > 0  # every observed point is in front of the camera
        np.testing.assert_allclose(np.percentile(depth, [0.1, 99.9]), f.meta["bounds"][k], rtol=1e-9)
    cam = read_colmap_cameras_bin(root / "sparse" / "0" / "cameras.bin")[1]
    assert f.cameras[0].fx == pytest.approx(cam.fx * f.cameras[0].width / cam.width, rel=1e-12)


@pytest.mark.real
def test_real_llff_cameras_bin_matches_pycolmap(tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    src = real_path("llff_fern", "sparse", "0", "cameras.bin")
    shutil.copy(src, tmp_path / "cameras.bin")  # pycolmap needs a whole model: add empty images and points
    (tmp_path / "images.bin").write_bytes(bytes(8))
    (tmp_path / "points3D.bin").write_bytes(bytes(8))
    ref = pycolmap.Reconstruction(str(tmp_path)).cameras[1]
    ours = read_colmap_cameras_bin(src)[1]
    assert ref.model.name == "SIMPLE_RADIAL" and (ours.width, ours.height) == (ref.width, ref.height)
    f, cx, cy, k = ref.params
    assert (ours.fx, ours.fy, ours.cx, ours.cy) == (f, f, cx, cy)
    np.testing.assert_array_equal(ours.dist, [k, 0, 0, 0])


# --- COLMAP via pycolmap -------------------------------------------------------------------------------------

def test_colmap_model_through_pycolmap(tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    rng = np.random.default_rng(1)
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(pycolmap.Camera(model="OPENCV", width=640, height=480,
                                                    params=[500, 510, 320, 240, 0.01, -0.02, 0.001, 0.002],
                                                    camera_id=1))
    rec.add_camera_with_trivial_rig(pycolmap.Camera(model="SIMPLE_PINHOLE", width=320, height=240,
                                                    params=[250, 160, 120], camera_id=2))
    q = rng.normal(size=(3, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    t = rng.normal(size=(3, 3))
    for i, name in enumerate(["c.jpg", "a.jpg", "b.jpg"]):
        rec.add_image_with_trivial_frame(pycolmap.Image(name=name, camera_id=1 + i % 2, image_id=i + 1),
                                         pycolmap.Rigid3d(pycolmap.Rotation3d(q[i]), t[i]))
    xyz = rng.normal(size=(5, 3))
    for x in xyz:
        rec.add_point3D(x, pycolmap.Track(), np.array([10, 20, 30], np.uint8))
    model = tmp_path / "sparse" / "0"
    model.mkdir(parents=True)
    rec.write(str(model))
    frames, cloud = read_colmap_model(model)
    assert [p.name for p in frames.image_paths] == ["a.jpg", "b.jpg", "c.jpg"]  # sorted by name
    assert frames.image_paths[0].parent == tmp_path / "images"
    for k, i in enumerate([1, 2, 0]):
        # pycolmap's quaternion is x y z w; Frames hold the inverse of cam_from_world
        cam_from_world = make_T(quat_xyzw_to_R(q[i]), t[i])
        np.testing.assert_allclose(frames.T_frame_cam[k], se3_inverse(cam_from_world), atol=1e-12)
    assert frames.cameras[0].model == "PINHOLE" and frames.cameras[0].fx == 250  # image "a" uses camera 2
    _same_camera(frames.cameras[2], CameraModel(640, 480, 500, 510, 320, 240, "OPENCV", [0.01, -0.02, 0.001, 0.002]))
    np.testing.assert_allclose(np.sort(cloud.xyz, axis=0), np.sort(xyz, axis=0))
    np.testing.assert_allclose(cloud.rgb, np.tile([10, 20, 30], (5, 1)) / 255, atol=1e-7)


def test_colmap_text_model_is_w_first(tmp_path):
    pycolmap = pytest.importorskip("pycolmap")
    rec = pycolmap.Reconstruction()
    rec.add_camera_with_trivial_rig(pycolmap.Camera(model="PINHOLE", width=64, height=48, params=[50, 50, 32, 24],
                                                    camera_id=1))
    q_xyzw = np.array([0.0, 0.0, np.sin(np.pi / 8), np.cos(np.pi / 8)])  # 45° about z
    rec.add_image_with_trivial_frame(pycolmap.Image(name="a.jpg", camera_id=1, image_id=1),
                                     pycolmap.Rigid3d(pycolmap.Rotation3d(q_xyzw), np.array([1.0, 2.0, 3.0])))
    rec.write_text(str(tmp_path))
    row = [ln for ln in (tmp_path / "images.txt").read_text().splitlines() if ln and not ln.startswith("#")][0]
    qw, qx, qy, qz = map(float, row.split()[1:5])  # images.txt: IMAGE_ID QW QX QY QZ TX TY TZ …
    np.testing.assert_allclose([qx, qy, qz, qw], q_xyzw, atol=1e-12)
    frames, _ = read_colmap_model(tmp_path, images_dir=tmp_path)
    R_cw = frames.T_frame_cam[0, :3, :3].T
    np.testing.assert_allclose(R_cw, quat_wxyz_to_R([qw, qx, qy, qz]), atol=1e-12)
    np.testing.assert_allclose(-R_cw @ frames.T_frame_cam[0, :3, 3], [1, 2, 3], atol=1e-12)


def test_colmap_missing_model(tmp_path):
    with pytest.raises(InputError, match="not found"):
        read_colmap_model(tmp_path / "none")
    (tmp_path / "m").mkdir()
    with pytest.raises(InputError, match="unreadable COLMAP model"):
        read_colmap_model(tmp_path / "m")
