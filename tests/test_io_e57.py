"""E57 import: scans written by pye57 (libE57Format) with known poses come back in the common frame."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from sapling_jax.io import InputError, read_cloud

pye57 = pytest.importorskip("pye57", reason="pye57 (extra 'e57') is not installed")


def _write(path, scans):
    e57 = pye57.E57(str(path), mode="w")
    for local, rgb, intensity, q_wxyz, t in scans:
        data = {"cartesianX": local[:, 0], "cartesianY": local[:, 1], "cartesianZ": local[:, 2],
                "colorRed": rgb[:, 0], "colorGreen": rgb[:, 1], "colorBlue": rgb[:, 2], "intensity": intensity}
        e57.write_scan_raw(data, rotation=np.asarray(q_wxyz, float), translation=np.asarray(t, float))
    e57.close()


def test_scans_are_mapped_by_their_poses(tmp_path):
    rng = np.random.default_rng(0)
    scans, truth = [], []
    for _ in range(2):
        local = rng.uniform(-5, 5, (500, 3))
        R = Rotation.from_rotvec(rng.normal(0, 1.0, 3))
        x, y, z, w = R.as_quat()
        t = rng.uniform(-50, 50, 3) + [600_000.0, 5_700_000.0, 100.0]  # UTM-sized: float64 all the way
        rgb = rng.integers(0, 256, (500, 3)).astype(np.uint8)
        scans.append((local, rgb, rng.uniform(0, 1, 500), (w, x, y, z), t))
        truth.append((R.apply(local) + t, rgb / 255.0))
    _write(tmp_path / "tls.e57", scans)
    cloud = read_cloud(tmp_path / "tls.e57")
    assert len(cloud) == 1000
    np.testing.assert_allclose(cloud.xyz, np.concatenate([p for p, _ in truth]), atol=1e-6)
    np.testing.assert_allclose(cloud.rgb, np.concatenate([c for _, c in truth]), atol=1e-6)
    np.testing.assert_array_equal(cloud.fields["scan"], np.repeat([0, 1], 500))
    np.testing.assert_allclose(cloud.fields["intensity"], np.concatenate([s[2] for s in scans]), atol=1e-6)


def test_broken_and_missing_files_name_the_file(tmp_path):
    bad = tmp_path / "broken.e57"
    bad.write_bytes(b"ASTM-E57" + b"\0" * 100)
    with pytest.raises(InputError, match="broken.e57.*not a readable E57"):
        read_cloud(bad)
    with pytest.raises(InputError, match="file not found"):
        read_cloud(tmp_path / "none.e57")
