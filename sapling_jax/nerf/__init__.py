"""Object-centric instant-NGP radiance field of one sapling, in JAX (issue 6).

Modules, one concept each: ``hash_encoding`` (multiresolution hash grid), ``sh`` (view encoding),
``field`` (density/colour MLPs, appearance, exposure, learned background), ``rays`` (cameras → rays,
box intersection), ``occupancy`` (grid + bitfield), ``sampling`` (static-shape marching, fixed budget),
``render`` (volume-rendering weights), ``renderer`` (``render_rays``, whole cameras), ``losses``,
``optim``, ``poses`` (pose plug-in protocol, fixed poses), ``data`` (Frames → rays), ``scene``
(specs from the config), ``train`` (``train(frames_train, cfg, out_dir, coupling=None)``),
``checkpoint``, ``trained`` (loading a run), ``pose_refine`` (test-view poses with the field frozen),
``export`` (metric point clouds).
"""
