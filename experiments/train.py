"""``sapling-jax train data=transforms.json out=DIR``: train the hash-grid NeRF of one sapling.

``data=PATH`` (a nerfstudio ``transforms.json`` or an LLFF folder with ``poses_bounds.npy``) is the
same as ``data.path=PATH``; ``data.downscale``, ``data.holdout_every`` and ``data.white_background``
set the images. Every ``data.holdout_every``-th image is held out (used by ``sapling-jax eval``).
Writes ``config.yaml``, ``checkpoints/``, ``tb/`` and ``train.json`` into ``out=``.
"""

from __future__ import annotations

import sys
from pathlib import Path

from omegaconf import DictConfig

from sapling_jax.io import InputError, read_llff, read_transforms_json
from sapling_jax.io.frames import Frames
from sapling_jax.nerf.data import check_frames, holdout_split, scene_box
from sapling_jax.nerf.train import TrainingDiverged, train


def load_frames(path: str | Path) -> Frames:
    """Frames of a ``transforms.json`` or of an LLFF folder; checked (poses, box)."""
    path = Path(path)
    if path.is_dir():
        frames = read_llff(path) if (path / "poses_bounds.npy").exists() else read_transforms_json(
            path / "transforms.json")
    elif path.exists():
        frames = read_transforms_json(path)
    else:
        raise InputError(path, "data not found (a transforms.json or an LLFF folder)")
    check_frames(frames, str(path))
    return frames


def split_frames(frames: Frames, holdout_every: int) -> tuple[Frames, Frames]:
    train_idx, test_idx = holdout_split(len(frames), holdout_every)
    return frames.subset(train_idx), frames.subset(test_idx)


def enable_compile_cache(path: str | None) -> None:
    """JAX's persistent compilation cache in ``path`` (``~`` expanded; None = off): the train step compiles
    once per shape, not once per sapling or per rerun."""
    if not path:
        return
    import jax

    jax.config.update("jax_compilation_cache_dir", str(Path(path).expanduser()))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 1.0)


def rewrite_data_override(argv: list[str]) -> list[str]:
    """``data=PATH`` → ``data.path=PATH`` (``data`` is also the node of ``data.downscale`` etc.)."""
    return [f"data.path={a[len('data='):]}" if a.startswith("data=") else a for a in argv]


def _app():
    from sapling_jax.pipeline.app import stage_app

    @stage_app("train")
    def run(cfg: DictConfig, out: Path) -> None:
        enable_compile_cache(cfg.train.get("compile_cache"))
        frames = load_frames(cfg.data.path)
        if frames.aabb is None and cfg.data.aabb is None:  # one box for the train and the test views
            frames.aabb = scene_box(frames, float(cfg.data.box_scale))
        frames_train, frames_test = split_frames(frames, int(cfg.data.holdout_every))
        try:
            res = train(frames_train, cfg, out, frames_val=frames_test if len(frames_test) else None)
        except TrainingDiverged as err:
            print(f"sapling-jax train: error: {err}", file=sys.stderr)
            sys.exit(3)
        print(f"trained {res.steps} steps in {res.seconds:.1f} s ({res.samples_per_second / 1e6:.3f} M samples/s), "
              f"batch PSNR {res.final_psnr:.2f} dB -> {out}")

    return run


def main() -> None:
    sys.argv = [sys.argv[0], *rewrite_data_override(sys.argv[1:])]
    _app()()


if __name__ == "__main__":
    main()
