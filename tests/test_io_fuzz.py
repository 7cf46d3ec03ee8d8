"""Fuzzing the text parsers: on any input they parse or raise InputError — never another exception."""

from __future__ import annotations

import tempfile
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sapling_jax.io import (
    InputError,
    read_calibration,
    read_cloud,
    read_gnss_csv,
    read_nmea,
    read_pose_graph,
    read_trajectory,
    read_transforms_json,
)

SEEDS = {
    "poses.csv": "# counter, sec, nsec, x, y, z, qx, qy, qz, qw\n0, 1700000000, 5, 1.5, -2, 3, 0, 0, 0.6, 0.8\n"
                 "1, 1700000001, 000000007, 1, 2, 3, 0, 0, 0, 1\n",
    "poses.tum": "# t x y z qx qy qz qw\n1305031102.160407 1 2 3 0 0 0.6 0.8\n1305031102.260407 1 2 3 0 0 0 1\n",
    "poses.kitti": "1 0 0 1 0 1 0 2 0 0 1 3\n1 0 0 1 0 0 -1 2 0 1 0 3\n",
    "cloud.xyz": "0.132 18.645 3.971\n0.132 18.684 3.96\n",
    "gnss.csv": "# alt_ref: msl\ntime_ns,lat_deg,lon_deg,alt_m,quality\n1,51.5,-1.25,80,4\n2,51.6,-1.26,81,4\n",
    "log.nmea": "NMEA,$GPGGA,234257.00,3725.590397,N,12210.422534,W,1,24,0.4,51.9,M,-28.4,M,,*63,1699400577561\n"
                "NMEA,$GPRMC,234257.00,A,3725.590397,N,12210.422534,W,000.0,,071123,,,A*65,1699400577566\n",
    "graph.g2o": "PLATFORM_ID 1\nGNSS_LLA_REF 51.5 -1.25 80\nVERTEX_SE3:QUAT_TIME 0 0 0 0 0 0 0 1 1 5\n"
                 "VERTEX_SE3:QUAT_TIME 1 1 0 0 0 0 0 1 2 0\nEDGE_SE3:QUAT 0 1 1 0 0 0 0 0 1 "
                 + " ".join(["1 0 0 0 0 0", "1 0 0 0 0", "1 0 0 0", "1 0 0", "1 0", "1"]) + "\n",
    "calibration.yaml": "cameras:\n  cam0:\n    width: 4\n    height: 3\n    model: OPENCV\n"
                        "    intrinsics: [2.0, 2.0, 2.0, 1.5]\n    distortion: [0.1, 0.0, 0.0, 0.0]\n"
                        "    T_base_cam: [[1, 0, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]]\n",
    "transforms.json": '{"fl_x": 2.0, "w": 4, "h": 3, "k1": 0.1, "frames": [{"file_path": "a.png", '
                       '"time_ns": 5, "transform_matrix": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]}]}',
    "ascii.ply": "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
                 "property uchar red\nproperty uchar green\nproperty uchar blue\nend_header\n"
                 "0 0 0 1 2 3\n1 1 1 4 5 6\n",
    "ascii.pcd": "VERSION 0.7\nFIELDS x y z rgb\nSIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\n"
                 "VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 2\nDATA ascii\n0 0 0 255\n1 1 1 65280\n",
}
READERS = {
    "poses.csv": lambda p: read_trajectory(p), "poses.tum": lambda p: read_trajectory(p, "tum"),
    "poses.kitti": lambda p: read_trajectory(p, "kitti"), "cloud.xyz": read_cloud, "gnss.csv": read_gnss_csv,
    "log.nmea": read_nmea, "graph.g2o": read_pose_graph, "calibration.yaml": read_calibration,
    "transforms.json": lambda p: read_transforms_json(p, check_images=False), "ascii.ply": read_cloud,
    "ascii.pcd": read_cloud,
}
NASTY = ["", " ", ",", "nan", "NaN", "inf", "-inf", "1e309", "-0", "99999999999999999999999", "0x1f", "1_000",
         "\t", "\n", "#", "*", "$", "é", "\x00", "{", "]", "e", ".", "-", "+1", "1.5", "0"]


@st.composite
def mutated(draw, seed: str):
    """The seed file with a few random edits: cut, insert a nasty token, duplicate or drop a line."""
    text = seed
    for _ in range(draw(st.integers(1, 4))):
        op = draw(st.sampled_from(["cut", "insert", "replace", "dup", "drop", "truncate"]))
        i = draw(st.integers(0, len(text)))
        if op == "cut":
            text = text[:i] + text[i + draw(st.integers(1, 8)):]
        elif op == "insert":
            text = text[:i] + draw(st.sampled_from(NASTY) | st.text(max_size=4)) + text[i:]
        elif op == "replace":
            toks = text.replace(",", " , ").split(" ")
            if toks:
                toks[draw(st.integers(0, len(toks) - 1))] = draw(st.sampled_from(NASTY))
            text = " ".join(toks).replace(" , ", ",")
        elif op in ("dup", "drop"):
            lines = text.splitlines(keepends=True)
            if lines:
                k = draw(st.integers(0, len(lines) - 1))
                lines = lines[:k + 1] + lines[k:] if op == "dup" else lines[:k] + lines[k + 1:]
            text = "".join(lines)
        else:
            text = text[:i]
    return text


_DIR = tempfile.TemporaryDirectory(prefix="sapling-io-fuzz-")


def _parse_or_input_error(name: str, data: str | bytes) -> None:
    p = Path(_DIR.name) / name
    if isinstance(data, str):
        p.write_bytes(data.encode("utf-8", errors="surrogatepass"))
    else:
        p.write_bytes(data)
    try:
        READERS[name](p)
    except InputError as e:
        assert e.path == str(p)  # every error names the file
        assert "\n" not in e.problem  # and is one line


FUZZ = settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)


@pytest.mark.parametrize("name", sorted(SEEDS))
def test_seed_files_parse(name):
    p = Path(_DIR.name) / name
    p.write_text(SEEDS[name])
    READERS[name](p)


@pytest.mark.parametrize("name", sorted(SEEDS))
def test_mutated_files(name):
    @FUZZ
    @given(mutated(SEEDS[name]))
    def run(text):
        _parse_or_input_error(name, text.encode("utf-8", errors="replace"))

    run()


@pytest.mark.parametrize("name", sorted(SEEDS))
def test_random_bytes(name):
    @settings(max_examples=15, deadline=None, derandomize=True)
    @given(st.binary(max_size=200) | st.text(alphabet="0123456789.,-e \n#$*abcnNfi", max_size=200))
    def run(data):
        _parse_or_input_error(name, data if isinstance(data, bytes) else data.encode())

    run()


def _binary_clouds(tmp: Path) -> dict[str, bytes]:
    """Small binary clouds of every format, written by us (so the test needs no real data)."""
    import numpy as np

    from sapling_jax.io import Cloud, write_cloud

    rng = np.random.default_rng(0)
    c = Cloud(rng.normal(size=(50, 3)) + 1000, rgb=rng.random((50, 3)), labels=rng.integers(0, 3, 50),
              fields={"intensity": rng.random(50).astype(np.float32)})
    out = {}
    for ext in (".ply", ".pcd", ".las", ".laz"):
        out[ext] = write_cloud(tmp / f"seed{ext}", c).read_bytes()
    return out


@pytest.mark.parametrize("ext", [".ply", ".pcd", ".las"])  # corrupt LAZ can take lazrs seconds per file
def test_corrupted_binary_clouds(ext):
    seed = _binary_clouds(Path(_DIR.name))[ext]

    @settings(max_examples=40, deadline=None, derandomize=True)
    @given(st.integers(0, len(seed)), st.lists(st.tuples(st.integers(0, len(seed) - 1), st.integers(0, 255)),
                                               max_size=6))
    def run(cut, flips):
        data = bytearray(seed[:cut] if cut < len(seed) // 2 else seed)
        for i, b in flips:
            if i < len(data):
                data[i] = b
        p = Path(_DIR.name) / f"corrupt{ext}"
        p.write_bytes(bytes(data))
        try:
            read_cloud(p)
        except InputError as e:
            assert e.path == str(p)

    run()


def test_truncated_laz():
    seed = _binary_clouds(Path(_DIR.name))[".laz"]
    p = Path(_DIR.name) / "cut.laz"
    for cut in (0, 50, 200, len(seed) // 2, len(seed) - 10):
        p.write_bytes(seed[:cut])
        with pytest.raises(InputError) as e:
            read_cloud(p)
        assert e.value.path == str(p)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.integers(-(2**63), 2**63 - 1))
def test_stamp_text_round_trip(t_ns):
    from sapling_jax.io import image_name_to_ns, ns_to_image_name, ns_to_seconds_text, seconds_text_to_ns

    text = ns_to_seconds_text(t_ns)
    assert seconds_text_to_ns(text) == t_ns
    assert seconds_text_to_ns(f"{text}e0") == t_ns  # the Decimal path agrees with the digit path
    if t_ns >= 0:
        assert image_name_to_ns(ns_to_image_name(t_ns, ".png")) == t_ns


@st.composite
def clouds(draw):
    import numpy as np

    from sapling_jax.io import Cloud

    n = draw(st.integers(0, 30))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    xyz = rng.normal(size=(n, 3)) * 10.0 ** draw(st.integers(-3, 7))
    rgb = rng.integers(0, 256, (n, 3)) / 255 if draw(st.booleans()) else None
    labels = rng.integers(-5, 300, n) if draw(st.booleans()) else None
    normals = rng.normal(size=(n, 3)) if draw(st.booleans()) else None
    dtypes = draw(st.lists(st.sampled_from(["u1", "i2", "u2", "i4", "u4", "f4", "f8"]), max_size=3))
    fields = {f"f{k}_{dt}": (rng.normal(size=n) * 100).astype(dt) for k, dt in enumerate(dtypes)}
    return Cloud(xyz, rgb, labels, normals, fields)


@pytest.mark.parametrize("ext", [".ply", ".pcd"])
def test_binary_cloud_round_trip_property(ext):
    import numpy as np

    from sapling_jax.io import write_cloud

    @settings(max_examples=25, deadline=None, derandomize=True)
    @given(clouds())
    def run(c):
        back = read_cloud(write_cloud(Path(_DIR.name) / f"prop{ext}", c))
        np.testing.assert_array_equal(back.xyz, c.xyz)
        for k in ("rgb", "labels", "normals"):
            a, b = getattr(back, k), getattr(c, k)
            assert (a is None) == (b is None)
            if b is not None:
                np.testing.assert_array_equal(a, b)
        assert set(back.fields) == set(c.fields)
        for k, v in c.fields.items():
            assert back.fields[k].dtype == v.dtype
            np.testing.assert_array_equal(back.fields[k], v)

    run()
