"""Object-centric instant-NGP radiance field of one sapling, in JAX (issue 6).

Modules, one concept each: ``hash_encoding`` (multiresolution hash grid), ``sh`` (view encoding),
``field`` (density/colour MLPs, appearance, exposure, learned background), ``rays`` (cameras → rays,
box intersection), ``occupancy`` (grid + bitfield), ``sampling`` (static-shape marching, fixed budget),
``render`` (volume-rendering weights, dense and on the packed sample buffer), ``renderer``
(``render_rays``, whole cameras), ``losses``,
``optim``, ``poses`` (pose plug-in protocol, fixed poses), ``data`` (Frames → rays, LiDAR depth maps),
``scene`` (specs from the config), ``parallel`` (the ray batch split over devices), ``train``,
``checkpoint``, ``trained`` (loading a run), ``compile_log`` (JIT seconds per function),
``pose_refine`` (test-view poses with the field frozen), ``consistency`` (multi-view depth check of
back-projected points), ``export`` (metric point clouds).

API other stages use:

- ``train.train(frames_train, cfg, out_dir, coupling=None, frames_val=None, images=None, depths=None)
  -> TrainResult`` (``model, params, grid, scene, pose_params, steps, seconds, samples_per_second, …``);
  ``cfg`` is the ``configs/train.yaml`` app config (``nerf.*``, ``data.*``, ``train.*``). Poses come from
  ``coupling.camera_poses(pose_params, cam_idx)`` inside the jitted step (``poses.FixedPoses`` when None),
  pose parameters get ``coupling.optimizer()``, ``coupling.loss(params, step)`` is added to the loss.
  With several devices (``jax.device_count() > 1``) the step splits the ray batch over them
  (``parallel.render_sharded``; parameters replicated) with no change to the call.
- ``renderer.render_rays(model, field_params, origins, dirs, image_idx, grid, spec, key=None,
  background=None, active=None)`` — pure, jit/grad-safe (``spec = result.scene.render`` or
  ``result.scene.eval_render()``; ``image_idx = -1`` is the mean appearance); ``rgb, depth, depth_median,
  acc, ray_complete, t_near, t_far`` per ray, ``weights``/``t`` per packed sample (B,), not (R, S);
  ``renderer.render_camera_rays(...)`` renders a whole view in chunks.
- ``pose_refine.refine_poses(model, params, grid, spec, T0 (M,4,4), d_cam [M], rgb [M], steps, lr, lr_final,
  n_rays) -> (T, losses)`` — test views' poses with the field frozen (eval and the coupling ablation).
- ``trained.load_trained(run_dir) -> TrainedField``; ``export.density_cloud / depth_cloud /
  remove_outliers / drop_floaters_above / to_frame`` → :class:`~sapling_jax.io.Cloud` (``depth_cloud``
  back-projects the median depth by default; ``min_views=k`` keeps points that ``k`` other views see at the
  same depth, off by default; ``sapling-jax export`` defaults to ``acc_threshold=0.5`` and drops the pieces
  floating above the crown; ``drop_floaters_above(cloud, eps, gap, box_top, stem)`` keeps a tip starting within ``gap``
  above the crown (the sapling: the largest piece and that of ``stem_base(xyz, centre_xy, axis_radius, ground,
  band)``, the stem's lowest point at the box centre) and drops other pieces reaching the box top;
  ``keep_sapling(cloud, centre_xy, eps, axis_radius, ground, band)`` keeps, above the ground band, only the pieces
  joined to the stem at the box centre).
  ``render_camera_rays(spread=True)`` also returns ``depth_spread`` (``t_¾ − t_¼``), ``normalised=True``
  ``depth_median_normalised`` (where ``A/2`` is reached; ``depth_cloud(normalised=True)`` back-projects it for
  any ``acc_threshold``: twigs thinner than a pixel).
- ``trained.load_trained`` builds no field and no optimiser (abstract templates; restored shapes are checked).
- Compile reuse: ``RenderSpec`` is a pytree (boxes and ``delta`` traced, ``n_steps``/``budget``/``background``
  static; still hashable); ``field.shared_field(model) -> (model', {"scene": ...})`` moves the hash ``N_l``
  and ``n_images`` into variables (``model'.apply({**params, **scene}, ...)``), so a jitted function
  taking ``model'`` static and the spec/variables as arguments compiles once per preset (``render_camera_rays``
  does this). ``nerf.model.image_bucket`` pads the appearance/exposure tables (``FieldSpec.n_rows``; a
  checkpoint's ``appearance`` has ``rows ≥ n_images``, the extra rows zero); ``compile_log.CompileLog`` counts
  trace/lower/XLA-compile seconds per jitted function and persistent-cache hits.
- ``lidar``: ``scan_rays(points_base, T_frame_base, T_base_lidar, offset) -> LidarRays`` (beams ``o, d, t_hit`` in
  the local frame), ``rays_in_box``, ``line_of_sight`` / ``lidar_losses`` (free space before ``t_hit − ε``,
  termination within ``±ε``); ``train(..., lidar=LidarRays)`` adds them (``nerf.loss.lidar_free/lidar_termination``,
  ``nerf.lidar.*``); the train stage reads ``nerf.lidar.session`` (scans, ``io.scans.read_scans``) placed by
  ``nerf.lidar.trajectory`` (the merged ``T_M1_base``).
- ``nerf.model.background_radius/background_levels``: the learned background on a sphere about the box (parallax)
  with a small hash grid over it (``RenderSpec.background_radius``; ``renderer.background_point``).
"""
