"""Shared fixtures: the real third-party data in ../shared/data/real (skipped when absent)."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

REPO = Path(__file__).resolve().parents[1]
REAL_DATA = REPO.parent / "shared" / "data" / "real"


def look_at(c: np.ndarray) -> np.ndarray:
    """OpenCV ``T_W_cam`` of a camera at ``c`` looking at the origin, image rows pointing down (world z up)."""
    z = -c / np.linalg.norm(c)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    T = np.eye(4)
    T[:3, :3] = np.stack([x, np.cross(z, x), z], 1)
    T[:3, 3] = c
    return T


def real_path(*parts: str) -> Path:
    """Path under ../shared/data/real; skips the calling test with a reason when it is absent."""
    p = REAL_DATA.joinpath(*parts)
    if not p.exists():
        pytest.skip(f"real data not available: {p} (a user's clone has no ../shared/data/real)")
    return p


@pytest.fixture
def real_data() -> Path:
    return real_path()


def chromium_image_check(page: Path) -> tuple[int, int]:
    """Open ``page`` in headless Chromium; return (images loaded, images broken) as the page reports them.

    Skips when no Chromium is installed (``apt-get install chromium``; scripts/setup.sh does it as root).
    """
    exe = shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")
    if exe is None:
        pytest.skip("chromium not installed (apt-get install chromium)")
    args = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            f"--user-data-dir={page.parent / '.chromium-profile'}", "--allow-file-access-from-files",
            "--virtual-time-budget=10000", "--dump-dom", page.resolve().as_uri()]
    dom = subprocess.run(args, capture_output=True, text=True, timeout=120).stdout
    shutil.rmtree(page.parent / ".chromium-profile", ignore_errors=True)
    ok = re.search(r'data-images-ok="(\d+)"', dom)
    bad = re.search(r'data-images-broken="(\d+)"', dom)
    assert ok and bad, f"report did not finish loading in Chromium: {dom[:300]!r}"
    return int(ok.group(1)), int(bad.group(1))


@pytest.fixture(scope="session")
def tiny_world(tmp_path_factory) -> Path:
    """The ``tiny`` synthetic world (seed 0), generated once per test session; returns its output folder."""
    from sapling_jax.synth.world import synthesize

    out = tmp_path_factory.mktemp("tiny_world")
    synthesize("tiny", out, seed=0)
    return out
