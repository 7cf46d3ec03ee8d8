"""COLMAP sparse models → :class:`Frames` + :class:`Cloud`, through pycolmap 4.x.

COLMAP stores ``cam_from_world`` (world → OpenCV camera; ``Rotation3d.quat`` is ``x y z w``); Frames hold
the inverse ``T_world_cam``. Camera models map onto :class:`CameraModel` (``SIMPLE_*`` and ``RADIAL``
become PINHOLE/OPENCV with the missing coefficients zero). Models without ``images.bin`` (LLFF releases
ship only ``cameras.bin`` and ``points3D.bin``) are read with :func:`read_colmap_points3D_bin` and
:func:`read_colmap_cameras_bin`.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np
import pycolmap

from ..geometry import make_T, quat_xyzw_to_R, se3_inverse
from .cameras import CameraModel
from .cloud import Cloud
from .errors import InputError
from .frames import Frames

# COLMAP model id → (name, number of parameters)
_MODELS = {0: ("SIMPLE_PINHOLE", 3), 1: ("PINHOLE", 4), 2: ("SIMPLE_RADIAL", 4), 3: ("RADIAL", 5),
           4: ("OPENCV", 8), 5: ("OPENCV_FISHEYE", 8), 6: ("FULL_OPENCV", 12)}


def camera_from_colmap(path, name: str, width: int, height: int, params) -> CameraModel:
    """Our camera for a COLMAP model name and parameter vector."""
    p = [float(v) for v in params]
    if name == "SIMPLE_PINHOLE":
        return CameraModel(width, height, p[0], p[0], p[1], p[2])
    if name == "PINHOLE":
        return CameraModel(width, height, *p[:4])
    if name == "SIMPLE_RADIAL":
        return CameraModel(width, height, p[0], p[0], p[1], p[2], "OPENCV", [p[3], 0, 0, 0])
    if name == "RADIAL":
        return CameraModel(width, height, p[0], p[0], p[1], p[2], "OPENCV", [p[3], p[4], 0, 0])
    if name in ("OPENCV", "OPENCV_FISHEYE"):
        return CameraModel(width, height, *p[:4], name, p[4:8])
    raise InputError(path, f"COLMAP camera model {name} is not supported")


def read_colmap_model(model_dir: str | Path, images_dir: str | Path | None = None) -> tuple[Frames, Cloud]:
    """Registered images (sorted by name) as Frames in the SfM frame ``"sfm"``, and the sparse points.

    ``images_dir`` defaults to ``<model_dir>/../../images`` for the usual ``sparse/0`` layout.
    """
    model_dir = Path(model_dir)
    if not model_dir.is_dir():
        raise InputError(model_dir, "COLMAP model folder not found")
    try:
        rec = pycolmap.Reconstruction(str(model_dir))
    except (RuntimeError, ValueError) as e:
        raise InputError(model_dir, f"unreadable COLMAP model: {str(e).splitlines()[0]}") from None
    if images_dir is None:
        images_dir = model_dir.parent.parent / "images" if model_dir.parent.name == "sparse" else model_dir / "images"
    images_dir = Path(images_dir)
    imgs = sorted((im for im in rec.images.values() if im.has_pose), key=lambda im: im.name)
    if not imgs:
        raise InputError(model_dir, "COLMAP model has no registered images")
    cams, T, names = [], [], []
    for im in imgs:
        c = rec.cameras[im.camera_id]
        cams.append(camera_from_colmap(model_dir, c.model.name, c.width, c.height, c.params))
        cfw = im.cam_from_world()
        T.append(se3_inverse(make_T(quat_xyzw_to_R(cfw.rotation.quat), cfw.translation)))
        names.append(im.name)
    frames = Frames([images_dir / n for n in names], cams, np.asarray(T), frame="sfm",
                    meta={"source": str(model_dir), "colmap_image_ids": [int(im.image_id) for im in imgs]})
    pts = list(rec.points3D.values())
    xyz = np.asarray([p.xyz for p in pts], np.float64).reshape(-1, 3)
    rgb = np.asarray([p.color for p in pts], np.float32).reshape(-1, 3) / 255
    cloud = Cloud(xyz, rgb, fields={"error": np.asarray([p.error for p in pts], np.float64),
                                    "track_length": np.asarray([p.track.length() for p in pts], np.int32)})
    return frames, cloud


def _unpack(path: Path, fmt: str, buf: bytes, off: int):
    try:
        return struct.unpack_from(fmt, buf, off), off + struct.calcsize(fmt)
    except struct.error:
        raise InputError(path, f"truncated COLMAP binary file at byte {off}") from None


def read_colmap_cameras_bin(path: str | Path) -> dict[int, CameraModel]:
    """``cameras.bin``: camera id → :class:`CameraModel`."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    buf = path.read_bytes()
    (n,), off = _unpack(path, "<Q", buf, 0)
    cams = {}
    for _ in range(n):
        (cid, model, w, h), off = _unpack(path, "<iiQQ", buf, off)
        if model not in _MODELS:
            raise InputError(path, f"unknown COLMAP camera model id {model}")
        name, k = _MODELS[model]
        params, off = _unpack(path, f"<{k}d", buf, off)
        cams[cid] = camera_from_colmap(path, name, w, h, params)
    return cams


def read_colmap_points3D_bin(path: str | Path) -> tuple[Cloud, list[np.ndarray]]:
    """``points3D.bin``: the points (rgb, ``error``, ``point3D_id`` fields) and each point's track image ids."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    buf = path.read_bytes()
    (n,), off = _unpack(path, "<Q", buf, 0)
    ids, xyz, rgb, err, tracks = [], [], [], [], []
    for _ in range(n):
        (pid, x, y, z, r, g, b, e, length), off = _unpack(path, "<QdddBBBdQ", buf, off)
        if off + 8 * length > len(buf):
            raise InputError(path, f"truncated track of point {pid}")
        tracks.append(np.frombuffer(buf, "<i4", 2 * length, off).reshape(length, 2)[:, 0].astype(np.int64))
        off += 8 * length
        ids.append(pid)
        xyz.append((x, y, z))
        rgb.append((r, g, b))
        err.append(e)
    if off != len(buf):
        raise InputError(path, f"{len(buf) - off} trailing bytes after {n} points")
    cloud = Cloud(np.asarray(xyz).reshape(-1, 3), np.asarray(rgb, np.float32).reshape(-1, 3) / 255,
                  fields={"error": np.asarray(err), "point3D_id": np.asarray(ids, np.int64)})
    return cloud, tracks
