"""sapling-jax: geo-localised sapling reconstruction in forests (Sapling-NeRF, JAX-first).

Stages, one sub-package each (see DESIGN.md): ``io`` (file formats), ``geometry`` (Lie groups,
alignment), ``georef`` (level 3, GNSS → ``T_E_M``), ``slam`` (level 2, multi-session merging, domes),
``sfm`` (COLMAP + Umeyama, loose coupling), ``nerf`` (hash-grid radiance field, export),
``coupling`` (joint Sim(3) + pose refinement), ``traits`` (height, skeleton, leaf/wood, change),
``eval`` (image, trajectory and cloud metrics), ``synth`` (synthetic forest with ground truth) and
``pipeline`` (orchestration: run, demo, tables).
"""

__version__ = "0.1.0"
