"""Images: file names ``<sec>.<nsec:09d>.<ext>`` ↔ int64 ns, and float32 RGB arrays in [0, 1]."""

from __future__ import annotations

import re
from pathlib import Path

import imageio.v3 as iio
import numpy as np

from .atomic import atomic_path
from .errors import InputError
from .stamps import ns_to_seconds_text

_NAME = re.compile(r"^(\d+)\.(\d{1,9})$")


def image_name_to_ns(name: str | Path) -> int:
    """``"1700000000.000012345.jpg"`` → ``1700000000000012345``.

    The fraction is decimal, so a shorter one is right-padded (``"12.5.jpg"`` = 12.5 s). Raises
    :class:`InputError` for any other name.
    """
    p = Path(name)
    m = _NAME.match(p.stem)
    if not m:
        raise InputError(p, "image name is not <sec>.<nsec:09d>.<ext>")
    return int(m.group(1)) * 1_000_000_000 + int(m.group(2).ljust(9, "0"))


def ns_to_image_name(t_ns: int, ext: str = ".jpg") -> str:
    """``1700000000000012345`` → ``"1700000000.000012345.jpg"`` (inverse of :func:`image_name_to_ns`)."""
    if int(t_ns) < 0:
        raise ValueError("image stamps must be non-negative")
    return ns_to_seconds_text(t_ns) + (ext if ext.startswith(".") else "." + ext)


def read_image(path: str | Path, white_background: bool = False) -> np.ndarray:
    """(H, W, 3) float32 in [0, 1]; grey is replicated, alpha is composited on white or dropped.

    With ``white_background`` an RGBA pixel becomes ``α·rgb + (1 - α)`` (NeRF synthetic convention).
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "image file not found")
    try:
        img = iio.imread(path)
    except (OSError, ValueError, SyntaxError) as e:
        raise InputError(path, f"unreadable image: {e}") from None
    if img.dtype == np.uint8:
        x = img.astype(np.float32) / 255
    elif img.dtype == np.uint16:
        x = img.astype(np.float32) / 65535
    elif img.dtype.kind == "f":
        x = img.astype(np.float32)
    else:
        raise InputError(path, f"unsupported pixel type {img.dtype}")
    if x.ndim == 2:
        x = x[..., None]
    if x.ndim != 3 or x.shape[-1] not in (1, 2, 3, 4):
        raise InputError(path, f"unsupported image shape {img.shape}")
    if x.shape[-1] in (2, 4):
        color, alpha = x[..., :-1], x[..., -1:]
        x = color * alpha + (1 - alpha) if white_background else color
    if x.shape[-1] == 1:
        x = np.repeat(x, 3, axis=-1)
    return np.ascontiguousarray(x)


def read_image_array(path: str | Path) -> np.ndarray:
    """The pixels exactly as stored (e.g. a uint8 label map or a 16-bit PNG), no conversion."""
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "image file not found")
    try:
        return iio.imread(path)
    except (OSError, ValueError, SyntaxError) as e:
        raise InputError(path, f"unreadable image: {e}") from None


def write_image(path: str | Path, img: np.ndarray) -> Path:
    """Write an (H, W, 3|4) or (H, W) image atomically; the format comes from the extension.

    Floats in [0, 1] (and bools) are written as 8-bit; uint8 as is; uint16 as is into a 16-bit PNG (label
    and depth maps stay exact). ``.png`` is lossless, ``.jpg`` quality 95.
    """
    a = np.asarray(img)
    suffix = Path(path).suffix.lower()
    if a.dtype == np.bool_:
        a = a.astype(np.uint8) * 255
    elif a.dtype.kind == "f":
        a = np.clip(np.round(np.nan_to_num(a.astype(np.float64)) * 255), 0, 255).astype(np.uint8)
    elif a.dtype == np.uint16 and suffix != ".png":
        raise ValueError(f"16-bit images need .png, not {suffix!r}")
    elif a.dtype not in (np.uint8, np.uint16):
        raise ValueError(f"write_image takes floats in [0, 1], bool, uint8 or uint16, not {a.dtype}")
    kwargs = {"quality": 95} if suffix in (".jpg", ".jpeg") else {}
    with atomic_path(path) as tmp:
        iio.imwrite(tmp, a, **kwargs)
    return Path(path)
