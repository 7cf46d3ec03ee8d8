"""Presets: the demo walk gives a NeRF enough dome views, the plot walk is hectare-scale (no rendering)."""

from __future__ import annotations

import numpy as np
import pytest

from sapling_jax.synth.plot import make_plot
from sapling_jax.synth.walk import plan_walk
from sapling_jax.synth.world import load_preset


def _walk(cfg: dict, variant: int = 0):
    n = len(cfg["saplings"]["heights_m"])
    plot = make_plot(dict(cfg["plot"], n_saplings=n), np.random.default_rng(0))
    return plot, plan_walk(plot, np.array(cfg["saplings"]["heights_m"]), cfg["walk"], 0,
                           np.random.default_rng(1), variant)


@pytest.mark.parametrize("preset", ["tiny", "demo", "plot"])
def test_every_sapling_gets_a_dome_per_session(preset):
    cfg = load_preset(preset)
    n = len(cfg["saplings"]["heights_m"])
    plot, walk = _walk(cfg)
    assert sorted(k for k, _, _ in walk.domes) == list(range(n))
    assert np.all(np.diff(walk.t_ns) > 0)
    # no pose inside a tree stem; the device stays above the ground
    xy = walk.T_W_base[:, :2, 3]
    for tr in plot.trees:
        assert np.min(np.linalg.norm(xy - tr.position[:2], axis=1)) > tr.stem_radius + 0.5
    step = round(cfg["walk"]["rate_hz"] / cfg["camera"]["dome_hz"])
    views = [np.sum((walk.in_dome == k) & (np.arange(len(walk.t_ns)) % step == 0)) for k in range(n)]
    if preset == "demo":
        assert cfg["camera"]["width"] >= 160 and len(cfg["sessions"]) == 2 and n == 2
        assert min(views) >= 40  # front-camera dome views per sapling and session
    if preset == "plot":
        assert cfg["plot"]["size_m"] >= 50
        span = np.ptp(walk.T_W_base[:, :2, 3], axis=0)
        assert np.all(span >= 0.75 * cfg["plot"]["size_m"])
        # a VILENS session has fewer than 1000 keyframes (pose ids 1000·k + i)
        assert (walk.t_ns[-1] - walk.t_ns[0]) * 1e-9 * cfg["slam"]["rate_hz"] < 1000


def test_sessions_start_in_different_places():
    cfg = load_preset("demo")
    _, a = _walk(cfg, 0)
    _, b = _walk(cfg, 1)
    assert np.linalg.norm(a.T_W_base[0, :3, 3] - b.T_W_base[0, :3, 3]) > 5.0
