"""Camera models and the rig calibration (``calibration.yaml``).

Cameras are OpenCV internally: x right, y down, z forward. ``T_base_cam`` maps camera points into
the device base frame (the frame the SLAM poses ``T_map_base`` are given for), so a camera pose in
the map is ``T_map_cam = T_map_base @ T_base_cam``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass
class CameraModel:
    """Pinhole intrinsics with optional distortion.

    Attributes:
        width, height: image size in pixels.
        fx, fy, cx, cy: pinhole intrinsics in pixels.
        model: ``"PINHOLE"`` (no distortion), ``"OPENCV"`` (k1 k2 p1 p2, optionally k3) or
            ``"OPENCV_FISHEYE"`` (k1..k4) — COLMAP's names.
        dist: distortion coefficients in that model's order.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    model: str = "PINHOLE"
    dist: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self) -> None:
        self.dist = np.asarray(self.dist, dtype=np.float64).reshape(-1)

    @property
    def K(self) -> np.ndarray:
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    def scaled(self, factor: float) -> CameraModel:
        """The same camera for images resized by ``factor`` (e.g. 0.5 for half size)."""
        w, h = int(round(self.width * factor)), int(round(self.height * factor))
        sx, sy = w / self.width, h / self.height
        return CameraModel(w, h, self.fx * sx, self.fy * sy, self.cx * sx, self.cy * sy, self.model, self.dist.copy())



def distort(x: np.ndarray, y: np.ndarray, model: str, k: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV (k1 k2 p1 p2 k3) or fisheye (k1..k4) distortion of normalised image coordinates ``x, y``."""
    if model == "OPENCV_FISHEYE":
        k = np.pad(k, (0, 4 - len(k)))
        r = np.hypot(x, y)
        th = np.arctan(r)
        thd = th * (1 + k[0] * th**2 + k[1] * th**4 + k[2] * th**6 + k[3] * th**8)
        s = np.where(r > 1e-12, thd / np.maximum(r, 1e-12), 1.0)
        return x * s, y * s
    k = np.pad(k, (0, max(0, 5 - len(k))))
    k1, k2, p1, p2, k3 = k[:5]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2**2 + k3 * r2**3
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    return xd, yd


def undistort(xd: np.ndarray, yd: np.ndarray, model: str, k: np.ndarray,
              iterations: int = 30) -> tuple[np.ndarray, np.ndarray]:
    """Invert :func:`distort`: normalised coordinates ``x, y`` whose distortion is ``xd, yd``, by Newton steps
    (numeric Jacobian)."""
    if model == "PINHOLE" or len(k) == 0 or not np.any(k):
        return xd, yd
    x, y = xd.copy(), yd.copy()
    eps = 1e-7
    for _ in range(iterations):
        fx, fy = distort(x, y, model, k)
        ex, ey = fx - xd, fy - yd
        ax, ay = distort(x + eps, y, model, k)
        bx, by = distort(x, y + eps, model, k)
        j00, j10 = (ax - fx) / eps, (ay - fy) / eps
        j01, j11 = (bx - fx) / eps, (by - fy) / eps
        det = j00 * j11 - j01 * j10
        det = np.where(np.abs(det) < 1e-12, 1e-12, det)
        x = x - (j11 * ex - j01 * ey) / det
        y = y - (-j10 * ex + j00 * ey) / det
    return x, y


def pixel_rays(camera: CameraModel, uv: np.ndarray | None = None) -> np.ndarray:
    """Camera-frame directions ``(x, y, 1)`` (..., 3) of the pixels ``uv`` (..., 2), by default every pixel centre
    ``(u + ½, v + ½)`` as an (H, W, 3) grid: the pixels undistorted to normalised coordinates."""
    if uv is None:
        u, v = np.meshgrid(np.arange(camera.width) + 0.5, np.arange(camera.height) + 0.5)
        uv = np.stack([u, v], -1)
    uv = np.asarray(uv, np.float64)
    x, y = undistort((uv[..., 0] - camera.cx) / camera.fx, (uv[..., 1] - camera.cy) / camera.fy,
                     camera.model, camera.dist)
    return np.stack([x, y, np.ones_like(x)], -1)


def project(points: np.ndarray, camera: CameraModel, T_local_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Pixel coordinates ``(N, 2)`` (distorted, pixel centres at ``+½``) of ``points`` (N, 3) in the frame of
    ``T_local_cam``, and their camera-frame ``z`` (N,)."""
    R, t = T_local_cam[:3, :3], T_local_cam[:3, 3]
    pc = (np.asarray(points, np.float64) - t) @ R
    z = pc[:, 2]
    zs = np.where(z > 1e-9, z, 1e-9)
    xd, yd = distort(pc[:, 0] / zs, pc[:, 1] / zs, camera.model, camera.dist)
    return np.stack([camera.fx * xd + camera.cx, camera.fy * yd + camera.cy], axis=1), z

@dataclass
class RigCalibration:
    """The device's cameras: ``cameras[name]`` and ``T_base_cam[name]`` (4×4), names like ``cam0``."""

    cameras: dict[str, CameraModel]
    T_base_cam: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)
