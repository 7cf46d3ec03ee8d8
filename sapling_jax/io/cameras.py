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


@dataclass
class RigCalibration:
    """The device's cameras: ``cameras[name]`` and ``T_base_cam[name]`` (4×4), names like ``cam0``."""

    cameras: dict[str, CameraModel]
    T_base_cam: dict[str, np.ndarray]
    meta: dict = field(default_factory=dict)
