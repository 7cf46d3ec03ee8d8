"""``calibration.yaml``: the rig's cameras (intrinsics, distortion) and ``T_base_cam<k>``.

Layout::

    cameras:
      cam0:
        width: 1440
        height: 1080
        model: OPENCV            # PINHOLE | OPENCV (k1 k2 p1 p2 [k3]) | OPENCV_FISHEYE (k1..k4)
        intrinsics: [fx, fy, cx, cy]
        distortion: [k1, k2, p1, p2]
        T_base_cam: [[r, r, r, t], [r, r, r, t], [r, r, r, t], [0, 0, 0, 1]]
    meta: {...}                  # optional, free-form
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import yaml

from .atomic import jsonable, write_text
from .cameras import CameraModel, RigCalibration
from .errors import InputError
from .text import read_text

N_DIST = {"PINHOLE": (0,), "OPENCV": (4, 5), "OPENCV_FISHEYE": (4,)}


def _matrix(path, name: str, value, shape) -> np.ndarray:
    try:
        a = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(path, f"{name} is not numeric") from None
    if a.shape != shape or not np.all(np.isfinite(a)):
        raise InputError(path, f"{name} must be {shape} finite numbers, got shape {a.shape}")
    return a


def check_rigid(path, name: str, T: np.ndarray) -> None:
    """``T`` is a proper rigid transform: orthonormal ``R`` with det +1 and bottom row ``0 0 0 1``."""
    R = T[:3, :3]
    if (np.abs(R @ R.T - np.eye(3)).max() > 1e-6 or np.linalg.det(R) < 0
            or not np.allclose(T[3], [0, 0, 0, 1])):
        raise InputError(path, f"{name} is not a rigid transform")


def read_calibration(path: str | Path) -> RigCalibration:
    path = Path(path)
    try:
        doc = yaml.safe_load(read_text(path))
    except yaml.YAMLError as e:
        line = getattr(getattr(e, "problem_mark", None), "line", None)
        line = None if line is None else line + 1
        raise InputError(path, f"invalid YAML: {getattr(e, 'problem', e)}", line) from None
    if not isinstance(doc, dict) or not isinstance(doc.get("cameras"), dict) or not doc["cameras"]:
        raise InputError(path, "expected a mapping with a non-empty 'cameras' mapping")
    cameras, T_base_cam = {}, {}
    for name, c in doc["cameras"].items():
        where = f"cameras.{name}"
        if not isinstance(c, dict):
            raise InputError(path, f"{where} is not a mapping")
        missing = [k for k in ("width", "height", "intrinsics", "T_base_cam") if k not in c]
        if missing:
            raise InputError(path, f"{where} lacks {', '.join(missing)}")
        model = str(c.get("model", "PINHOLE"))
        if model not in N_DIST:
            raise InputError(path, f"{where}.model {model!r} is not one of {sorted(N_DIST)}")
        try:
            dist = np.asarray(c.get("distortion") or [], dtype=np.float64).reshape(-1)
        except (TypeError, ValueError):
            raise InputError(path, f"{where}.distortion is not a list of numbers") from None
        if len(dist) not in N_DIST[model] or not np.all(np.isfinite(dist)):
            raise InputError(path, f"{where}.distortion has {len(dist)} values; {model} takes {N_DIST[model]}")
        fx, fy, cx, cy = _matrix(path, f"{where}.intrinsics", c["intrinsics"], (4,))
        w, h = c["width"], c["height"]
        if not (isinstance(w, int) and isinstance(h, int) and w > 0 and h > 0) or fx <= 0 or fy <= 0:
            raise InputError(path, f"{where}: width/height must be positive integers and fx, fy > 0")
        T = _matrix(path, f"{where}.T_base_cam", c["T_base_cam"], (4, 4))
        check_rigid(path, f"{where}.T_base_cam", T)
        cameras[str(name)] = CameraModel(w, h, fx, fy, cx, cy, model, dist)
        T_base_cam[str(name)] = T
    meta = doc.get("meta") or {}
    return RigCalibration(cameras, T_base_cam, dict(meta) if isinstance(meta, dict) else {"meta": meta})


def write_calibration(path: str | Path, rig: RigCalibration) -> Path:
    cams = {}
    for name, cam in rig.cameras.items():
        cams[name] = {
            "width": int(cam.width), "height": int(cam.height), "model": cam.model,
            "intrinsics": [float(cam.fx), float(cam.fy), float(cam.cx), float(cam.cy)],
            "distortion": [float(d) for d in cam.dist],
            "T_base_cam": np.asarray(rig.T_base_cam[name], dtype=np.float64).tolist(),
        }
    doc = {"cameras": cams}
    if rig.meta:
        doc["meta"] = jsonable(rig.meta)
    return write_text(path, yaml.safe_dump(doc, sort_keys=False, default_flow_style=None))
