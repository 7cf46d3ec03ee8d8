"""PLY point clouds (ascii, binary little/big endian); written binary little endian.

Vertex properties map to :class:`Cloud` as ``x y z`` (float64 written), ``red green blue`` (uchar, ushort or
float in [0, 1]), ``nx ny nz``, ``label``/``class``/``scalar_label`` → ``labels``; every other scalar
property becomes ``fields[name]`` (CloudCompare's ``scalar_`` prefix is dropped). Other elements
(faces, edges) are skipped.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .atomic import atomic_path
from .cloud import Cloud
from .errors import InputError
from .text import cast_column, parse_number_rows

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_NAMES = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int", "u4": "uint",
          "f4": "float", "f8": "double"}
_LABEL_NAMES = ("label", "labels", "class", "classification", "scalar_label")


def _parse_header(path: Path, raw: bytes):
    end = raw.find(b"end_header")
    if not raw.startswith(b"ply") or end < 0:
        raise InputError(path, "not a PLY file (no 'ply' magic or no end_header)", 1)
    nl = raw.find(b"\n", end)
    body_start = len(raw) if nl < 0 else nl + 1
    header = raw[:end].decode("ascii", errors="replace").splitlines()
    fmt, elements = None, []
    for lineno, line in enumerate(header, start=1):
        tok = line.split()
        if not tok or tok[0] in ("ply", "comment", "obj_info"):
            continue
        if tok[0] == "format":
            if len(tok) < 2 or tok[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise InputError(path, f"unknown PLY format {line!r}", lineno)
            fmt = tok[1]
        elif tok[0] == "element":
            if len(tok) != 3 or not tok[2].isdigit():
                raise InputError(path, f"bad element line {line!r}", lineno)
            elements.append((tok[1], int(tok[2]), []))
        elif tok[0] == "property":
            if not elements:
                raise InputError(path, "property before any element", lineno)
            if len(tok) == 5 and tok[1] == "list" and tok[2] in _TYPES and tok[3] in _TYPES:
                elements[-1][2].append((tok[4], ("list", _TYPES[tok[2]], _TYPES[tok[3]])))
            elif len(tok) == 3 and tok[1] in _TYPES:
                elements[-1][2].append((tok[2], _TYPES[tok[1]]))
            else:
                raise InputError(path, f"bad property line {line!r}", lineno)
        else:
            raise InputError(path, f"unknown PLY header keyword {tok[0]!r}", lineno)
    if fmt is None:
        raise InputError(path, "PLY header has no format line")
    for name, _, props in elements:
        names = [p[0] for p in props]
        if len(set(names)) != len(names):
            raise InputError(path, f"element {name!r} repeats a property name: {names}")
    return fmt, elements, body_start, len(header) + 1


def _read_vertices(path: Path, fmt: str, elements, raw: bytes, body_start: int, header_lines: int) -> np.ndarray:
    """The vertex element as a structured array (elements before it are parsed and dropped)."""
    if fmt == "ascii":
        lines = raw[body_start:].decode("ascii", errors="replace").splitlines()
        row = 0
        for name, count, props in elements:
            if name != "vertex":
                row += count  # ascii elements take one line per item, lists included
                continue
            if any(isinstance(p[1], tuple) for p in props):
                raise InputError(path, "list properties in the vertex element are not supported")
            if row + count > len(lines):
                raise InputError(path, f"file ends after {max(0, len(lines) - row)} of {count} vertices",
                                 header_lines + len(lines) + 1)
            first = header_lines + row + 1
            vals = parse_number_rows(path, lines[row:row + count], first, len(props), "vertex")
            out = np.empty(count, np.dtype([(p, t) for p, t in props]))
            for k, (p, t) in enumerate(props):
                out[p] = cast_column(path, vals[:, k], np.dtype(t), first, p)
            return out
        raise InputError(path, "PLY has no vertex element")
    order = "<" if fmt == "binary_little_endian" else ">"
    offset = body_start
    for name, count, props in elements:
        if any(isinstance(p[1], tuple) for p in props):
            if name == "vertex":
                raise InputError(path, "list properties in the vertex element are not supported")
            break  # a list element (faces) after the vertices: nothing further is needed
        dtype = np.dtype([(p, order + t) for p, t in props])
        nbytes = dtype.itemsize * count
        if name == "vertex":
            if offset + nbytes > len(raw):
                raise InputError(path, f"binary body truncated: {len(raw) - offset} of {nbytes} vertex bytes")
            return np.frombuffer(raw, dtype, count, offset)
        offset += nbytes
    raise InputError(path, "PLY has no vertex element (or it follows a list element)")


def read_ply(path: str | Path) -> Cloud:
    path = Path(path)
    if not path.is_file():
        raise InputError(path, "file not found")
    raw = path.read_bytes()
    fmt, elements, body_start, header_lines = _parse_header(path, raw)
    v = _read_vertices(path, fmt, elements, raw, body_start, header_lines)
    names = list(v.dtype.names)
    for c in "xyz":
        if c not in names:
            raise InputError(path, f"vertex element has no {c!r} property")
    xyz = np.stack([v[c].astype(np.float64) for c in "xyz"], axis=1)
    used = {"x", "y", "z"}
    rgb = None
    if all(c in names for c in ("red", "green", "blue")):
        cols = np.stack([v[c] for c in ("red", "green", "blue")], axis=1)
        scale = np.iinfo(cols.dtype).max if cols.dtype.kind in "ui" else 1  # uchar 255, ushort 65535
        rgb = cols.astype(np.float32) / np.float32(scale)
        used |= {"red", "green", "blue"}
    normals = None
    if all(c in names for c in ("nx", "ny", "nz")):
        normals = np.stack([v[c].astype(np.float64) for c in ("nx", "ny", "nz")], axis=1)
        used |= {"nx", "ny", "nz"}
    labels = None
    for name in _LABEL_NAMES:
        if name in names:
            lab = v[name]
            if lab.dtype.kind in "iu" or np.array_equal(lab, np.round(lab)):  # float labels only when integral
                labels = lab.astype(np.int32)
                used.add(name)
            break
    fields = {}
    for name in names:
        if name not in used:
            key = name[len("scalar_"):] if name.startswith("scalar_") else name
            fields[key] = v[name].astype(v.dtype[name].newbyteorder("="))
    if not np.all(np.isfinite(xyz)):
        raise InputError(path, f"{int((~np.isfinite(xyz).all(1)).sum())} vertices have non-finite coordinates")
    return Cloud(xyz, rgb, labels, normals, fields)


def _ply_storable(name: str, val: np.ndarray) -> np.ndarray:
    """``val`` in a PLY scalar type without losing a value (PLY has no 64-bit integers)."""
    if val.dtype.str[1:] in _NAMES:
        return val
    if val.dtype.kind == "b":
        return val.astype(np.uint8)
    if val.dtype.kind == "f":
        return val.astype(np.float64)
    for t in (np.int32, np.uint32):
        if val.dtype.kind in "iu" and np.array_equal(val.astype(t), val):
            return val.astype(t)
    raise ValueError(f"field {name!r} ({val.dtype}) does not fit a PLY type losslessly; use .pcd or .las")


def write_ply(path: str | Path, cloud: Cloud) -> Path:
    """Binary little-endian PLY: float64 ``x y z`` (lossless), uchar colour (8-bit), int ``label``."""
    cols: list[tuple[str, np.ndarray]] = [(c, cloud.xyz[:, k]) for k, c in enumerate("xyz")]
    if cloud.rgb is not None:
        rgb8 = np.clip(np.round(cloud.rgb.astype(np.float64) * 255), 0, 255).astype(np.uint8)
        cols += [(c, rgb8[:, k]) for k, c in enumerate(("red", "green", "blue"))]
    if cloud.normals is not None:
        cols += [(c, cloud.normals[:, k]) for k, c in enumerate(("nx", "ny", "nz"))]
    if cloud.labels is not None:
        cols.append(("label", cloud.labels.astype(np.int32)))
    for name, val in cloud.fields.items():
        val = np.asarray(val)
        if val.ndim != 1:
            raise ValueError(f"PLY stores scalar fields only; field {name!r} has shape {val.shape}")
        cols.append((name, _ply_storable(name, val)))
    dtype = np.dtype([(n, "<" + v.dtype.str[1:]) for n, v in cols])
    data = np.empty(len(cloud), dtype)
    for n, v in cols:
        data[n] = v
    header = ["ply", "format binary_little_endian 1.0", "comment sapling-jax", f"element vertex {len(cloud)}"]
    header += [f"property {_NAMES[v.dtype.str[1:]]} {n}" for n, v in cols]
    header.append("end_header")
    with atomic_path(path) as tmp:
        with open(tmp, "wb") as f:
            f.write(("\n".join(header) + "\n").encode("ascii"))
            f.write(data.tobytes())
    return Path(path)
