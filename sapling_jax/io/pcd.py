"""PCD point clouds (PCL v0.7: ascii, binary, binary_compressed); written binary.

``VIEWPOINT tx ty tz qw qx qy qz`` (quaternion **w first**) becomes ``Cloud.viewpoint`` (4×4, sensor →
world). Fields: ``x y z`` → ``xyz``; ``rgb``/``rgba`` (packed ``0x00RRGGBB`` in a float or uint) →
``rgb``; ``normal_x normal_y normal_z`` → ``normals``; ``label`` → ``labels``; the rest → ``fields``
(``COUNT > 1`` fields as (N, count)).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from ..geometry import R_to_quat_wxyz, make_T, quat_wxyz_to_R
from .atomic import atomic_path
from .cloud import Cloud
from .errors import InputError
from .text import cast_column, parse_number_rows

_HEADER_KEYS = ("VERSION", "FIELDS", "SIZE", "TYPE", "COUNT", "WIDTH", "HEIGHT", "VIEWPOINT", "POINTS", "DATA")
_NORMALS = ("normal_x", "normal_y", "normal_z")


def _lzf_decompress(src: bytes, out_len: int) -> bytes:
    """LibLZF decompression (the ``binary_compressed`` codec of PCL)."""
    out = bytearray()
    i, n = 0, len(src)
    while i < n:
        ctrl = src[i]
        i += 1
        if ctrl < 32:  # literal run of ctrl + 1 bytes
            out += src[i:i + ctrl + 1]
            i += ctrl + 1
        else:  # back reference
            length = ctrl >> 5
            if length == 7:
                length += src[i]
                i += 1
            ref = len(out) - ((ctrl & 0x1F) << 8) - src[i] - 1
            i += 1
            if ref < 0:
                raise ValueError("LZF back reference before start of output")
            n_copy = length + 2
            if ref + n_copy <= len(out):  # no overlap: one slice copy
                out += out[ref:ref + n_copy]
            else:  # overlapping run (repeats a short pattern): byte by byte
                for _ in range(n_copy):
                    out.append(out[ref])
                    ref += 1
    if len(out) != out_len:
        raise ValueError(f"LZF output is {len(out)} bytes, header says {out_len}")
    return bytes(out)


def _parse_header(path: Path, raw: bytes):
    hdr: dict[str, list[str]] = {}
    pos = 0
    lineno = 0
    while True:
        lineno += 1
        nl = raw.find(b"\n", pos)
        if nl < 0:
            raise InputError(path, "PCD header has no DATA line", lineno)
        line = raw[pos:nl].decode("ascii", errors="replace").strip()
        pos = nl + 1
        if not line or line.startswith("#"):
            continue
        tok = line.split()
        if tok[0] not in _HEADER_KEYS:
            raise InputError(path, f"unknown PCD header keyword {tok[0]!r}", lineno)
        hdr[tok[0]] = tok[1:]
        if tok[0] == "DATA":
            return hdr, pos, lineno


def _viewpoint(path: Path, vals: list[str]) -> np.ndarray | None:
    try:
        v = np.asarray([float(x) for x in vals], dtype=np.float64)
    except ValueError:
        raise InputError(path, f"bad VIEWPOINT {' '.join(vals)!r}") from None
    if v.shape != (7,) or not np.all(np.isfinite(v)):
        raise InputError(path, f"VIEWPOINT needs 7 finite values (tx ty tz qw qx qy qz), got {vals}")
    if abs(np.linalg.norm(v[3:]) - 1.0) > 1e-3:
        raise InputError(path, f"VIEWPOINT quaternion norm {np.linalg.norm(v[3:]):.6g} is not 1")
    if np.allclose(v, [0, 0, 0, 1, 0, 0, 0]):
        return None
    return make_T(quat_wxyz_to_R(v[3:]), v[:3])


def read_pcd(path: str | Path) -> Cloud:
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    raw = path.read_bytes()
    hdr, body, header_lines = _parse_header(path, raw)
    for key in ("FIELDS", "SIZE", "TYPE", "DATA"):
        if key not in hdr:
            raise InputError(path, f"PCD header has no {key} line")
    names = hdr["FIELDS"]
    k = len(names)
    counts = hdr.get("COUNT", ["1"] * k)
    if not (len(hdr["SIZE"]) == len(hdr["TYPE"]) == len(counts) == k):
        raise InputError(path, "FIELDS, SIZE, TYPE and COUNT have different lengths")
    try:
        counts = [int(c) for c in counts]
        sizes = [int(s) for s in hdr["SIZE"]]
        width = int(hdr.get("WIDTH", ["0"])[0])
        height = int(hdr.get("HEIGHT", ["1"])[0])
        n = int(hdr["POINTS"][0]) if "POINTS" in hdr else width * height
    except (ValueError, IndexError):
        raise InputError(path, "non-integer SIZE, COUNT, WIDTH, HEIGHT or POINTS") from None
    if any(c < 1 or c > 1 << 16 for c in counts) or any(s not in (1, 2, 4, 8) for s in sizes) or n < 0:
        raise InputError(path, f"bad COUNT {counts}, SIZE {sizes} or POINTS {n}")
    kinds = {"F": "f", "I": "i", "U": "u"}
    try:
        fmts = [f"<{kinds[t]}{s}" for t, s in zip(hdr["TYPE"], sizes, strict=True)]
        dtype = np.dtype([(nm if nm != "_" else f"_pad{i}", f, (c,) if c > 1 else ())
                          for i, (nm, f, c) in enumerate(zip(names, fmts, counts, strict=True))])
    except (KeyError, TypeError, ValueError):
        raise InputError(path, f"unsupported FIELDS/TYPE/SIZE {names} {hdr['TYPE']} {hdr['SIZE']}") from None
    mode = hdr["DATA"][0] if hdr["DATA"] else ""
    if mode == "ascii":
        rows = raw[body:].decode("ascii", errors="replace").splitlines()
        rows = [(i, r) for i, r in enumerate(rows, start=header_lines + 1) if r.strip()]
        if len(rows) < n:
            raise InputError(path, f"file ends after {len(rows)} of {n} points", header_lines + len(rows) + 1)
        linenos = [i for i, _ in rows[:n]]
        flat = parse_number_rows(path, [r for _, r in rows[:n]], linenos, sum(counts), "point", allow_nan=True)
        data = np.empty(n, dtype)
        col = 0
        for nm, c in zip(dtype.names, counts, strict=True):
            base = dtype[nm].base
            if base.kind in "ui":
                vals = np.stack([cast_column(path, flat[:, col + j], base, linenos, nm) for j in range(c)], 1)
            else:
                vals = flat[:, col:col + c].astype(base)
            data[nm] = vals if c > 1 else vals[:, 0]
            col += c
    elif mode == "binary":
        if len(raw) - body < n * dtype.itemsize:
            raise InputError(path, f"binary body truncated: {len(raw) - body} of {n * dtype.itemsize} bytes")
        data = np.frombuffer(raw, dtype, n, body)
    elif mode == "binary_compressed":
        if len(raw) - body < 8:
            raise InputError(path, "binary_compressed body truncated")
        csize, usize = np.frombuffer(raw, "<u4", 2, body)
        try:
            buf = _lzf_decompress(raw[body + 8: body + 8 + int(csize)], int(usize))
        except (ValueError, IndexError) as e:
            raise InputError(path, f"corrupt binary_compressed body: {e}") from None
        if len(buf) < n * dtype.itemsize:
            raise InputError(path, "binary_compressed body holds fewer points than POINTS")
        data = np.empty(n, dtype)
        off = 0
        for nm in dtype.names:  # compressed PCD stores each field as one contiguous column
            fdt = dtype[nm]
            data[nm] = np.frombuffer(buf, fdt.base, n * max(1, int(np.prod(fdt.shape))), off).reshape(
                (n, *fdt.shape))
            off += n * fdt.itemsize
    else:
        raise InputError(path, f"unknown PCD DATA mode {mode!r}", header_lines)
    return _to_cloud(path, data, hdr)


def _to_cloud(path: Path, data: np.ndarray, hdr) -> Cloud:
    names = list(data.dtype.names)
    for c in "xyz":
        if c not in names:
            raise InputError(path, f"PCD has no {c!r} field")
    xyz = np.stack([data[c].astype(np.float64) for c in "xyz"], axis=1)
    used = {"x", "y", "z"}
    rgb = None
    for nm in ("rgb", "rgba"):
        if nm in names:
            packed = np.ascontiguousarray(data[nm]).view(np.uint32)
            rgb = np.stack([(packed >> s) & 0xFF for s in (16, 8, 0)], axis=1).astype(np.float32) / 255
            used.add(nm)
            break
    normals = None
    if all(c in names for c in _NORMALS):
        normals = np.stack([data[c].astype(np.float64) for c in _NORMALS], axis=1)
        used |= set(_NORMALS)
    labels = None
    if "label" in names:
        labels = data["label"].astype(np.int32)
        used.add("label")
    fields = {nm: np.array(data[nm]) for nm in names if nm not in used and not nm.startswith("_pad")}
    # PCL marks invalid points of organised clouds with NaN: those are dropped, everything else must be finite
    finite = np.isfinite(xyz).all(axis=1)
    cloud = Cloud(xyz, rgb, labels, normals, fields, _viewpoint(path, hdr.get("VIEWPOINT", ["0", "0", "0",
                                                                                          "1", "0", "0", "0"])))
    return cloud if finite.all() else cloud.select(finite)


def write_pcd(path: str | Path, cloud: Cloud) -> Path:
    """Binary PCD v0.7: float64 ``x y z`` (lossless), packed ``rgb`` (uint), ``normal_*``, ``label``, fields."""
    cols: list[tuple[str, np.ndarray]] = [(c, cloud.xyz[:, k]) for k, c in enumerate("xyz")]
    if cloud.rgb is not None:
        rgb8 = np.clip(np.round(cloud.rgb.astype(np.float64) * 255), 0, 255).astype(np.uint32)
        cols.append(("rgb", (rgb8[:, 0] << 16) | (rgb8[:, 1] << 8) | rgb8[:, 2]))
    if cloud.normals is not None:
        cols += [(c, cloud.normals[:, k]) for k, c in enumerate(_NORMALS)]
    if cloud.labels is not None:
        cols.append(("label", cloud.labels.astype(np.int32)))
    for name, val in cloud.fields.items():
        val = np.asarray(val)
        if val.dtype.kind not in "uif" or val.dtype.itemsize not in (1, 2, 4, 8):
            val = val.astype(np.float64)
        cols.append((name, val))
    dtype = np.dtype([(n, "<" + v.dtype.str[1:], v.shape[1:]) for n, v in cols])
    data = np.empty(len(cloud), dtype)
    for n, v in cols:
        data[n] = v
    if cloud.viewpoint is None:
        vp = [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    else:
        vp = [*cloud.viewpoint[:3, 3], *R_to_quat_wxyz(cloud.viewpoint[:3, :3])]
    header = [
        "# .PCD v0.7 - Point Cloud Data file format (sapling-jax)",
        "VERSION 0.7",
        "FIELDS " + " ".join(n for n, _ in cols),
        "SIZE " + " ".join(str(v.dtype.itemsize) for _, v in cols),
        "TYPE " + " ".join({"f": "F", "i": "I", "u": "U"}[v.dtype.kind] for _, v in cols),
        "COUNT " + " ".join(str(int(np.prod(v.shape[1:]))) for _, v in cols),
        f"WIDTH {len(cloud)}",
        "HEIGHT 1",
        "VIEWPOINT " + " ".join(f"{x:.17g}" for x in vp),
        f"POINTS {len(cloud)}",
        "DATA binary",
    ]
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(("\n".join(header) + "\n").encode("ascii"))
            f.write(data.tobytes())
    return Path(path)
