"""LLFF ``poses_bounds.npy`` → :class:`Frames`.

Each row is a 3×5 matrix ``[R | t | hwf]`` (flattened) and ``near, far``. ``R``'s columns are the
camera's **down, right, back** axes in the world, so the OpenCV axes (right, down, forward) are
``R_cv = [r₁, r₀, −r₂]``. ``hwf`` = height, width, focal of the full-size images; the principal point
is the image centre. Rows belong to the images sorted by name.
"""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np

from .cameras import CameraModel
from .errors import InputError
from .frames import Frames

IMAGE_EXTS = (".png", ".jpg", ".jpeg")


def llff_to_opencv(R_llff: np.ndarray) -> np.ndarray:
    """Rotation with [down, right, back] columns → OpenCV [right, down, forward] columns."""
    R = np.asarray(R_llff, dtype=np.float64)
    return np.stack([R[..., :, 1], R[..., :, 0], -R[..., :, 2]], axis=-1)


def _images_dir(root: Path, factor: int | None) -> Path:
    if factor is not None:
        d = root / ("images" if factor == 1 else f"images_{factor}")
        if not d.is_dir():
            raise InputError(d, "LLFF image folder not found")
        return d
    candidates = [root / "images"] + sorted(root.glob("images_*"))
    for d in candidates:
        if d.is_dir():
            return d
    raise InputError(root, "no images/ or images_<k>/ folder")


def read_llff(root: str | Path, factor: int | None = None) -> Frames:
    """Frames from ``root/poses_bounds.npy`` and ``root/images[_factor]/``; ``meta["bounds"]`` = (N, 2) near/far.

    Intrinsics are scaled to the size of the images actually found (``factor=None``: ``images/`` if present,
    else the first ``images_<k>/``).
    """
    root = Path(root)
    pb_path = root / "poses_bounds.npy"
    if not pb_path.is_file():
        raise InputError(pb_path, "file not found")
    try:
        pb = np.load(pb_path, allow_pickle=False)
    except (ValueError, OSError) as e:
        raise InputError(pb_path, f"unreadable .npy: {e}") from None
    if pb.ndim != 2 or pb.shape[1] != 17 or not np.all(np.isfinite(pb)):
        raise InputError(pb_path, f"expected (N, 17) finite values, got {pb.shape}")
    P = pb[:, :15].reshape(-1, 3, 5)
    img_dir = _images_dir(root, factor)
    images = sorted(p for p in img_dir.iterdir() if p.suffix.lower() in IMAGE_EXTS)
    if len(images) != len(pb):
        raise InputError(img_dir, f"{len(images)} images for {len(pb)} poses in {pb_path.name}")
    h_img, w_img = iio.improps(images[0]).shape[:2]
    T = np.tile(np.eye(4), (len(pb), 1, 1))
    T[:, :3, :3] = llff_to_opencv(P[:, :, :3])
    T[:, :3, 3] = P[:, :, 3]
    if np.abs(T[:, :3, :3] @ np.swapaxes(T[:, :3, :3], 1, 2) - np.eye(3)).max() > 1e-4:
        raise InputError(pb_path, "pose rotations are not orthonormal")
    cams = []
    for h, w, f in P[:, :, 4]:
        s = w_img / w
        if abs(h * s - h_img) > 1:
            raise InputError(pb_path, f"images are {w_img}×{h_img}, poses say {w:g}×{h:g} (aspect differs)")
        cams.append(CameraModel(int(w_img), int(h_img), float(f * s), float(f * s), w_img / 2, h_img / 2))
    return Frames(images, cams, T, frame="sfm", meta={"source": str(pb_path), "bounds": pb[:, 15:].copy()})
