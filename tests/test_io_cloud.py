"""Cloud files (PLY, PCD, XYZ, LAS/LAZ): round trips, open3d/laspy/numpy as oracles on real and written files."""

from __future__ import annotations

import numpy as np
import pytest

from sapling_jax.io import Cloud, InputError, read_cloud, write_cloud

try:
    from tests.conftest import real_path
except ImportError:
    from conftest import real_path

o3d = pytest.importorskip("open3d")


def _cloud(n=200, seed=0, utm=True):
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(-50, 50, (n, 3)) + ([600_000.0, 5_700_000.0, 80.0] if utm else 0.0)
    normals = rng.normal(size=(n, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return Cloud(xyz, rgb=rng.integers(0, 256, (n, 3)) / 255, labels=rng.integers(0, 4, n), normals=normals,
                 fields={"intensity": rng.random(n).astype(np.float32),
                         "ring": rng.integers(0, 32, n).astype(np.uint16), "gps_time": rng.random(n) * 1e5})


@pytest.mark.parametrize("ext", [".ply", ".pcd"])
def test_ply_pcd_round_trip_is_lossless(tmp_path, ext):
    c = _cloud()
    back = read_cloud(write_cloud(tmp_path / f"c{ext}", c))
    np.testing.assert_array_equal(back.xyz, c.xyz)  # float64 on disk: every bit kept
    np.testing.assert_array_equal(back.rgb, c.rgb)  # 8-bit colour values survive exactly
    np.testing.assert_array_equal(back.labels, c.labels)
    np.testing.assert_array_equal(back.normals, c.normals)
    assert set(back.fields) == set(c.fields)
    for k, v in c.fields.items():
        np.testing.assert_array_equal(back.fields[k], v)
        assert back.fields[k].dtype == v.dtype


def test_ply_64_bit_integers(tmp_path):
    small = Cloud(np.zeros((2, 3)), fields={"id": np.array([1, 2], np.int64)})
    np.testing.assert_array_equal(read_cloud(write_cloud(tmp_path / "a.ply", small)).fields["id"], [1, 2])
    stamps = Cloud(np.zeros((2, 3)), fields={"t_ns": np.array([1_700_000_000_000_000_001, 2], np.int64)})
    with pytest.raises(ValueError, match="losslessly"):
        write_cloud(tmp_path / "b.ply", stamps)
    np.testing.assert_array_equal(read_cloud(write_cloud(tmp_path / "b.pcd", stamps)).fields["t_ns"],
                                  stamps.fields["t_ns"])  # PCD has 8-byte integers


def test_xyz_round_trip(tmp_path):
    c = _cloud()
    back = read_cloud(write_cloud(tmp_path / "c.xyz", c))
    np.testing.assert_array_equal(back.xyz, c.xyz)
    np.testing.assert_array_equal(back.rgb, c.rgb)
    np.testing.assert_array_equal(np.loadtxt(tmp_path / "c.xyz")[:, :3], c.xyz)  # numpy as the oracle


@pytest.mark.parametrize("ext", [".las", ".laz"])
def test_las_round_trip_utm_to_a_tenth_of_a_millimetre(tmp_path, ext):
    c = _cloud()
    back = read_cloud(write_cloud(tmp_path / f"c{ext}", c))
    assert np.abs(back.xyz - c.xyz).max() <= 0.5e-4 + 1e-9  # scale 0.1 mm, rounding to the nearest step
    np.testing.assert_allclose(back.rgb, c.rgb, atol=1 / 65535)
    np.testing.assert_array_equal(back.labels, c.labels)
    np.testing.assert_array_equal(back.fields["gps_time"], c.fields["gps_time"])  # a standard LAS dimension
    np.testing.assert_array_equal(back.fields["intensity"], c.fields["intensity"])  # extra dim (float32)
    np.testing.assert_array_equal(back.fields["ring"], c.fields["ring"])
    np.testing.assert_allclose(back.normals, c.normals)


def test_las_labels_beyond_a_byte_and_float_standard_field(tmp_path):
    c = Cloud(np.zeros((3, 3)), labels=[0, 300, -1])
    np.testing.assert_array_equal(read_cloud(write_cloud(tmp_path / "c.las", c)).labels, [0, 300, -1])
    # a float 'user_data' does not fit LAS's uint8 user_data: kept as an extra dimension under its own name
    back = read_cloud(write_cloud(tmp_path / "d.las", Cloud(np.zeros((2, 3)), fields={"user_data": [0.5, 1.0]})))
    np.testing.assert_array_equal(back.fields["user_data"], [0.5, 1.0])


@pytest.mark.parametrize("ext", [".ply", ".pcd"])
def test_open3d_reads_what_we_write(tmp_path, ext):
    c = _cloud(utm=False)
    p = write_cloud(tmp_path / f"c{ext}", c)
    pc = o3d.t.io.read_point_cloud(str(p))  # the tensor reader: open3d's legacy PCD reader drops float64 xyz
    np.testing.assert_array_equal(pc.point.positions.numpy(), c.xyz)
    colors = pc.point.colors.numpy()
    np.testing.assert_allclose(colors / (255.0 if colors.dtype == np.uint8 else 1.0), c.rgb, atol=1e-6)
    np.testing.assert_allclose(pc.point.normals.numpy(), c.normals, atol=1e-12)
    if ext == ".ply":
        np.testing.assert_allclose(np.asarray(o3d.io.read_point_cloud(str(p)).points), c.xyz, atol=1e-12)


@pytest.mark.parametrize("ext,kw", [(".ply", {"write_ascii": True}), (".ply", {}),
                                    (".pcd", {"write_ascii": True}), (".pcd", {}), (".pcd", {"compressed": True})])
def test_we_read_what_open3d_writes(tmp_path, ext, kw):
    c = _cloud(utm=False)
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(c.xyz))
    pc.colors = o3d.utility.Vector3dVector(c.rgb.astype(np.float64))
    pc.normals = o3d.utility.Vector3dVector(c.normals)
    p = tmp_path / f"o3d{ext}"
    assert o3d.io.write_point_cloud(str(p), pc, **kw)
    back = read_cloud(p)
    atol = 1e-4 if kw.get("write_ascii") else 1e-12  # open3d's ascii writers print only a few digits
    np.testing.assert_allclose(back.xyz, c.xyz, atol=atol)
    np.testing.assert_allclose(back.rgb, c.rgb, atol=1e-6)
    np.testing.assert_allclose(back.normals, c.normals, atol=atol)


def test_big_endian_ply_with_16_bit_colour_and_alpha(tmp_path):
    dt = np.dtype([("x", ">f8"), ("y", ">f8"), ("z", ">f8"), ("red", ">u2"), ("green", ">u2"), ("blue", ">u2"),
                   ("alpha", "u1"), ("class", ">f4")])
    v = np.array([(1.5, -2.0, 600000.25, 65535, 0, 32768, 7, 2.0), (0, 0, 0, 0, 65535, 0, 255, 1.0)], dt)
    props = [("x", "double"), ("y", "double"), ("z", "double"), ("red", "ushort"), ("green", "ushort"),
             ("blue", "ushort"), ("alpha", "uchar"), ("class", "float")]
    header = ("ply\nformat binary_big_endian 1.0\nelement vertex 2\n" + "".join(f"property {t} {n}\n" for n, t in props)
              + "element face 0\nproperty list uchar int vertex_indices\nend_header\n")
    (tmp_path / "be.ply").write_bytes(header.encode() + v.tobytes())
    c = read_cloud(tmp_path / "be.ply")
    np.testing.assert_array_equal(c.xyz, [[1.5, -2.0, 600000.25], [0, 0, 0]])
    np.testing.assert_allclose(c.rgb, [[1, 0, 32768 / 65535], [0, 1, 0]], rtol=1e-6)
    np.testing.assert_array_equal(c.labels, [2, 1])
    np.testing.assert_array_equal(c.fields["alpha"], [7, 255])


def test_pcd_viewpoint_is_w_first(tmp_path):
    s = np.sqrt(0.5)
    p = tmp_path / "v.pcd"
    p.write_text("VERSION 0.7\nFIELDS x y z label\nSIZE 4 4 4 4\nTYPE F F F I\nCOUNT 1 1 1 1\nWIDTH 2\nHEIGHT 1\n"
                 f"VIEWPOINT 1 2 3 {s} {s} 0 0\nPOINTS 2\nDATA ascii\n0 1 0 7\n1 0 0 2\n")
    c = read_cloud(p)
    # q = (w, x, y, z) = (cos 45°, sin 45°, 0, 0): 90° about x, so y ↦ z
    np.testing.assert_allclose(c.viewpoint[:3, :3], [[1, 0, 0], [0, 0, -1], [0, 1, 0]], atol=1e-12)
    np.testing.assert_allclose(c.viewpoint[:3, 3], [1, 2, 3])
    np.testing.assert_array_equal(c.labels, [7, 2])
    np.testing.assert_allclose(c.transformed(c.viewpoint).xyz[0], [1, 2, 4], atol=1e-12)
    back = read_cloud(write_cloud(tmp_path / "w.pcd", c))
    np.testing.assert_allclose(back.viewpoint, c.viewpoint, atol=1e-15)
    header = (tmp_path / "w.pcd").read_bytes().split(b"DATA")[0].decode()
    vp = [line.split()[1:] for line in header.splitlines() if line.startswith("VIEWPOINT")][0]
    np.testing.assert_allclose(np.asarray(vp, float), [1, 2, 3, s, s, 0, 0], atol=1e-15)  # written w first


# --- real files ----------------------------------------------------------------------------------------------

@pytest.mark.real
@pytest.mark.parametrize("name", ["adtree_tree1.xyz", "adtree_tree7.xyz"])
def test_real_xyz_matches_numpy(name):
    path = real_path("trees", name)
    np.testing.assert_array_equal(read_cloud(path).xyz, np.loadtxt(path))


@pytest.mark.real
@pytest.mark.parametrize("name", ["pytlidar_tree_1.las", "treels_pine.laz"])
def test_real_las_laz(tmp_path, name):
    laspy = pytest.importorskip("laspy")
    path = real_path("trees", name)
    c = read_cloud(path)
    las = laspy.read(path)
    assert len(c) == las.header.point_count
    # the stored integers times the header's scale plus offset, done here by hand
    raw = np.stack([np.asarray(las.points.array[k], np.float64) for k in ("X", "Y", "Z")], axis=1)
    np.testing.assert_array_equal(c.xyz, raw * las.header.scales + las.header.offsets)
    np.testing.assert_array_equal(c.labels, np.asarray(las.classification))
    if np.any(las.header.maxs != 0):  # some writers leave the header bounds empty
        np.testing.assert_allclose(c.xyz.max(0), las.header.maxs, atol=las.header.scales.max())
    back = read_cloud(write_cloud(tmp_path / f"again{path.suffix}", c))
    assert np.abs(back.xyz - c.xyz).max() <= 0.5e-4 + 1e-9
    np.testing.assert_array_equal(back.labels, c.labels)
    for k, v in c.fields.items():
        np.testing.assert_array_equal(back.fields[k], v)


@pytest.mark.real
@pytest.mark.parametrize("rel,scalar", [(("lidar_pair", "source.ply"), "scalar_intensity"),
                                        (("lidar_pair", "target.ply"), "scalar_intensity"),
                                        (("lidar_seq_hku_mb", "Scans", "000000.pcd"), "intensity"),
                                        (("lidar_seq_hku_mb", "Scans", "000200.pcd"), "intensity")])
def test_real_ply_pcd_match_open3d(tmp_path, rel, scalar):
    path = real_path(*rel)
    c = read_cloud(path)
    ref = o3d.t.io.read_point_cloud(str(path))
    np.testing.assert_array_equal(c.xyz, ref.point.positions.numpy().astype(np.float64))
    np.testing.assert_array_equal(c.fields["intensity"], ref.point[scalar].numpy()[:, 0])
    assert c.viewpoint is None  # VIEWPOINT 0 0 0 1 0 0 0 is the identity
    back = read_cloud(write_cloud(tmp_path / f"again{path.suffix}", c))
    np.testing.assert_array_equal(back.xyz, c.xyz)
    np.testing.assert_array_equal(back.fields["intensity"], c.fields["intensity"])


# --- malformed input -----------------------------------------------------------------------------------------

def _ply(body: bytes, n=2, fmt="binary_little_endian") -> bytes:
    return (f"ply\nformat {fmt} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\n"
            "end_header\n").encode() + body


MALFORMED = {
    "ply truncated binary": ("a.ply", _ply(np.zeros(5, "<f4").tobytes()), "truncated", None),
    "ply no magic": ("b.ply", b"plx\nend_header\n", "not a PLY", 1),
    "ply ascii short row": ("c.ply", _ply(b"0 0 0\n1 1\n", fmt="ascii"), "2 values, expected 3", 9),
    "ply ascii NaN": ("d.ply", _ply(b"0 0 0\nnan 1 1\n", fmt="ascii"), "not finite", 9),
    "ply ascii uchar range": ("q.ply", b"ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                              b"property float z\nproperty uchar red\nend_header\n0 0 0 300\n", "not a uint8", 9),
    "pcd NaN label": ("r.pcd", b"FIELDS x y z label\nSIZE 4 4 4 4\nTYPE F F F U\nPOINTS 1\nDATA ascii\n1 2 3 nan\n",
                      "not a uint32", 6),
    "ply unknown keyword": ("e.ply", b"ply\nformat ascii 1.0\nelemnt vertex 1\nend_header\n", "keyword", 3),
    "pcd truncated": ("f.pcd", b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 3\nDATA binary\n" + bytes(20),
                      "truncated", None),
    "pcd ascii short row": ("g.pcd", b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 2\nDATA ascii\n1 2 3\n4 5\n",
                            "2 values, expected 3", 7),
    "pcd missing rows": ("h.pcd", b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nPOINTS 3\nDATA ascii\n1 2 3\n",
                         "1 of 3 points", 7),
    "pcd field counts": ("i.pcd", b"FIELDS x y z\nSIZE 4 4\nTYPE F F F\nPOINTS 0\nDATA ascii\n", "lengths", None),
    "pcd bad viewpoint": ("j.pcd", b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nVIEWPOINT 0 0 0 2 0 0 0\nPOINTS 0\n"
                                   b"DATA ascii\n", "quaternion", None),
    "pcd no data": ("k.pcd", b"FIELDS x y z\nSIZE 4 4 4\nTYPE F F F\n", "no DATA", 4),
    "xyz columns": ("l.xyz", b"1 2 3\n1 2\n", "2 columns", 2),
    "xyz NaN": ("m.xyz", b"1 2 3\n1 nan 3\n", "not finite", 2),
    "xyz text": ("n.xyz", b"1 2 3\n1 b 3\n", "not a number", 2),
    "las garbage": ("o.las", b"LASF" + bytes(50), "unreadable", None),
    "extension": ("p.obj", b"", "unknown cloud extension", None),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_clouds(tmp_path, case):
    name, data, match, line = MALFORMED[case]
    p = tmp_path / name
    p.write_bytes(data)
    with pytest.raises(InputError, match=match) as e:
        read_cloud(p)
    assert e.value.path == str(p) and e.value.line == line


def test_missing_cloud(tmp_path):
    for ext in (".ply", ".pcd", ".xyz", ".las"):
        with pytest.raises(InputError, match="not found"):
            read_cloud(tmp_path / f"none{ext}")
