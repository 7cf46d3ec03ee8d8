"""Figure writing: atomic, and the pyplot figure released (every stage of a run shares one process)."""

import pytest


def test_write_figure_is_atomic_and_closes_the_figure(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from sapling_jax.io import write_figure

    fig, ax = plt.subplots()
    ax.plot([0, 1], [1, 0])
    path = write_figure(tmp_path / "plot.png", fig, dpi=50)
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert fig.number not in plt.get_fignums()  # a run's stages share one process: figures must not pile up
    fig, _ = plt.subplots()
    with pytest.raises(ValueError, match="not supported"):
        write_figure(tmp_path / "bad.nosuchformat", fig, dpi=50)
    assert not list(tmp_path.glob("bad*")) and fig.number not in plt.get_fignums()
