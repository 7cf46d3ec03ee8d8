"""nerfstudio ``transforms.json`` ↔ :class:`Frames`.

On disk ``transform_matrix`` is OpenGL camera-to-world (x right, y up, camera looks along −z); in memory
poses are OpenCV (x right, y down, z forward): ``T_cv = T_gl · diag(1, −1, −1, 1)`` (its own inverse).
Intrinsics ``fl_x fl_y cx cy w h`` (or ``camera_angle_x``), distortion ``k1 k2 k3 k4 p1 p2`` and
``camera_model`` may be given globally and overridden per frame. Our extra keys: ``frame``, ``offset``
(re-centring, local + offset = frame coordinates), ``aabb`` ([[min], [max]], local), ``epsg``,
``T_E_frame`` (4×4) and per-frame ``time_ns``. Other keys are kept in ``meta`` and written back.
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from .atomic import jsonable, write_json
from .cameras import CameraModel
from .errors import InputError
from .frames import Frames
from .text import read_text

GL_FROM_CV = np.diag([1.0, -1.0, -1.0, 1.0])
_INTRINSIC_KEYS = ("fl_x", "fl_y", "cx", "cy", "w", "h", "k1", "k2", "k3", "k4", "p1", "p2", "camera_model",
                   "camera_angle_x", "camera_angle_y", "is_fisheye")
_OUR_KEYS = ("frame", "offset", "aabb", "epsg", "T_E_frame")
_FRAME_KEYS = ("file_path", "transform_matrix", "mask_path", "time_ns")


def opengl_to_opencv(T: np.ndarray) -> np.ndarray:
    """Camera-to-world OpenGL → OpenCV (flip the camera's y and z axes); also the inverse map."""
    return np.asarray(T, dtype=np.float64) @ GL_FROM_CV


def _num(path, where: str, v, positive: bool = False) -> float:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (positive and v <= 0):
        raise InputError(path, f"{where} = {v!r} is not a {'positive ' if positive else ''}finite number")
    return float(v)


def _camera(path, where: str, d: dict, image_path: Path | None) -> CameraModel:
    """Camera from the merged global + per-frame keys ``d``."""
    w, h = d.get("w"), d.get("h")
    if w is None or h is None:  # NeRF-synthetic files omit the size: take it from the image
        if image_path is None or not image_path.is_file():
            raise InputError(path, f"{where}: no w/h and no image to take the size from")
        h, w = iio.improps(image_path).shape[:2]
    w, h = int(_num(path, f"{where}.w", w, True)), int(_num(path, f"{where}.h", h, True))
    if "fl_x" in d:
        fx = _num(path, f"{where}.fl_x", d["fl_x"], True)
    elif "camera_angle_x" in d:
        fx = 0.5 * w / math.tan(0.5 * _num(path, f"{where}.camera_angle_x", d["camera_angle_x"], True))
    else:
        raise InputError(path, f"{where}: no fl_x or camera_angle_x")
    if "fl_y" in d:
        fy = _num(path, f"{where}.fl_y", d["fl_y"], True)
    elif "camera_angle_y" in d and "fl_x" not in d:
        fy = 0.5 * h / math.tan(0.5 * _num(path, f"{where}.camera_angle_y", d["camera_angle_y"], True))
    else:
        fy = fx
    cx = _num(path, f"{where}.cx", d.get("cx", w / 2))
    cy = _num(path, f"{where}.cy", d.get("cy", h / 2))
    k = {n: _num(path, f"{where}.{n}", d.get(n, 0.0)) for n in ("k1", "k2", "k3", "k4", "p1", "p2")}
    model = d.get("camera_model", "OPENCV_FISHEYE" if d.get("is_fisheye") else "OPENCV")
    if model == "OPENCV_FISHEYE":
        dist = [k["k1"], k["k2"], k["k3"], k["k4"]]
    elif model in ("OPENCV", "PINHOLE"):
        if k["k4"] != 0:
            raise InputError(path, f"{where}: k4 is only used by OPENCV_FISHEYE")
        dist = [k["k1"], k["k2"], k["p1"], k["p2"]] + ([k["k3"]] if k["k3"] != 0 else [])
        model = "PINHOLE" if not any(dist) else "OPENCV"
        dist = dist if any(dist) else []
    else:
        raise InputError(path, f"{where}: camera_model {model!r} is not OPENCV, OPENCV_FISHEYE or PINHOLE")
    return CameraModel(w, h, fx, fy, cx, cy, model, np.asarray(dist))


def _matrix(path, where: str, v, shape) -> np.ndarray:
    """``v`` as a finite float array of ``shape`` (any of the shapes when given a list of them)."""
    try:
        a = np.asarray(v, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(path, f"{where} is not a numeric array of shape {shape}") from None
    if a.shape not in (shape if isinstance(shape, list) else [shape]) or not np.all(np.isfinite(a)):
        raise InputError(path, f"{where} must be {shape} finite numbers, got shape {a.shape}")
    return a


def _image_path(root: Path, file_path: str) -> Path:
    """``root / file_path``; NeRF-synthetic files omit the extension (``./train/r_0``), so try ``.png``."""
    p = root / file_path
    if not p.suffix and not p.exists() and p.with_suffix(".png").is_file():
        return p.with_suffix(".png")
    return p


def read_transforms_json(path: str | Path, check_images: bool = True) -> Frames:
    """Read a nerfstudio ``transforms.json``; image paths are resolved against its folder.

    With ``check_images`` every image (and mask) must exist; the error names the missing files.
    """
    path = Path(path)
    try:
        doc = json.loads(read_text(path))
    except json.JSONDecodeError as e:
        raise InputError(path, f"invalid JSON: {e.msg}", e.lineno) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("frames"), list) or not doc["frames"]:
        raise InputError(path, "expected an object with a non-empty 'frames' list")
    root = path.parent
    glob = {k: doc[k] for k in _INTRINSIC_KEYS if k in doc}
    images, masks, cams, poses, stamps, extras = [], [], [], [], [], []
    for n, fr in enumerate(doc["frames"]):
        where = f"frames[{n}]"
        if not isinstance(fr, dict) or "file_path" not in fr or "transform_matrix" not in fr:
            raise InputError(path, f"{where} needs file_path and transform_matrix")
        img = _image_path(root, str(fr["file_path"]))
        T = _matrix(path, f"{where}.transform_matrix", fr["transform_matrix"], [(4, 4), (3, 4)])
        if T.shape == (3, 4):
            T = np.vstack([T, [0, 0, 0, 1]])
        if not np.allclose(T[3], [0, 0, 0, 1]):
            raise InputError(path, f"{where}.transform_matrix must be 4×4 (or 3×4) with last row 0 0 0 1")
        R = T[:3, :3]
        if np.abs(R @ R.T - np.eye(3)).max() > 1e-3 or np.linalg.det(R) < 0:
            raise InputError(path, f"{where}.transform_matrix rotation is not orthonormal")
        images.append(img)
        masks.append(root / str(fr["mask_path"]) if "mask_path" in fr else None)
        cams.append(_camera(path, where, {**glob, **{k: fr[k] for k in _INTRINSIC_KEYS if k in fr}}, img))
        poses.append(opengl_to_opencv(T))
        t = fr.get("time_ns", 0)
        if isinstance(t, bool) or not isinstance(t, int):
            raise InputError(path, f"{where}.time_ns must be an integer (nanoseconds)")
        stamps.append(t)
        extras.append({k: v for k, v in fr.items() if k not in _FRAME_KEYS and k not in _INTRINSIC_KEYS})
    if any(m is None for m in masks) and any(m is not None for m in masks):
        raise InputError(path, "mask_path is given for some frames but not all")
    if check_images:
        missing = [p for p in images + [m for m in masks if m is not None] if not p.is_file()]
        if missing:
            shown = ", ".join(str(p) for p in missing[:5])
            raise InputError(path, f"{len(missing)} image/mask file(s) missing: {shown}"
                                   + (" …" if len(missing) > 5 else ""))
    offset = _matrix(path, "offset", doc.get("offset", [0, 0, 0]), (3,))
    aabb = _matrix(path, "aabb", doc["aabb"], (2, 3)) if "aabb" in doc else None
    T_E = _matrix(path, "T_E_frame", doc["T_E_frame"], (4, 4)) if "T_E_frame" in doc else None
    epsg = doc.get("epsg")
    if epsg is not None and (isinstance(epsg, bool) or not isinstance(epsg, int)):
        raise InputError(path, f"epsg must be an integer code, got {epsg!r}")
    meta = {k: v for k, v in doc.items() if k not in _INTRINSIC_KEYS and k not in _OUR_KEYS and k != "frames"}
    meta["source"] = str(path)
    if any(extras):
        meta["frame_extras"] = extras
    return Frames(images, cams, np.asarray(poses), np.asarray(stamps, np.int64), offset, str(doc.get("frame", "")),
                  aabb, None if masks[0] is None else masks, epsg, T_E, meta)


def _camera_keys(cam: CameraModel) -> dict:
    d = {"camera_model": "OPENCV" if cam.model == "PINHOLE" else cam.model, "fl_x": float(cam.fx),
         "fl_y": float(cam.fy), "cx": float(cam.cx), "cy": float(cam.cy), "w": int(cam.width), "h": int(cam.height)}
    names = ("k1", "k2", "k3", "k4") if cam.model == "OPENCV_FISHEYE" else ("k1", "k2", "p1", "p2", "k3")
    d.update({n: float(v) for n, v in zip(names, cam.dist, strict=False)})
    return d


def _rel(p: Path, root: Path) -> str:
    try:
        return os.path.relpath(Path(p).resolve(), root.resolve())
    except ValueError:  # another drive on Windows
        return str(Path(p).resolve())


def write_transforms_json(path: str | Path, frames: Frames) -> Path:
    """Write ``frames`` as nerfstudio ``transforms.json`` (OpenGL poses, paths relative to its folder)."""
    path = Path(path)
    root = path.parent
    doc: dict = _camera_keys(frames.cameras[0]) if len(frames) else {}
    reserved = {"source", "frame_extras", "frames", *_INTRINSIC_KEYS, *_OUR_KEYS}
    doc.update({k: v for k, v in frames.meta.items() if k not in reserved})
    doc["frame"] = frames.frame
    doc["offset"] = frames.offset.tolist()
    if frames.aabb is not None:
        doc["aabb"] = frames.aabb.tolist()
    if frames.epsg is not None:
        doc["epsg"] = int(frames.epsg)
    if frames.T_E_frame is not None:
        doc["T_E_frame"] = np.asarray(frames.T_E_frame, np.float64).tolist()
    extras = frames.meta.get("frame_extras") or [{}] * len(frames)
    out = []
    for n in range(len(frames)):
        fr = dict(extras[n]) if n < len(extras) else {}
        fr["file_path"] = _rel(frames.image_paths[n], root)
        fr["transform_matrix"] = opengl_to_opencv(frames.T_frame_cam[n]).tolist()
        fr["time_ns"] = int(frames.t_ns[n])
        if frames.mask_paths is not None:
            fr["mask_path"] = _rel(frames.mask_paths[n], root)
        cam = _camera_keys(frames.cameras[n])
        fr.update({k: v for k, v in cam.items() if doc.get(k) != v})
        for k in ("k1", "k2", "k3", "k4", "p1", "p2"):  # a frame without a coefficient the global camera has
            if k in doc and k not in cam:
                fr[k] = 0.0
        out.append(fr)
    doc["frames"] = out
    return write_json(path, jsonable(doc))
