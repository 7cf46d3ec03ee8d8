"""Level 2: multi-session LiDAR map merging into session 1's frame ``M1``, and sapling dome windows.

Modules (imported explicitly; ``merge``/``registration`` pull in open3d): ``scan_context`` (place
descriptors), ``registration`` (FPFH + RANSAC, point-to-plane / GICP ICP), ``loops`` (candidates,
gates, consistency), ``pose_graph`` (open3d global optimisation with a robust loop kernel),
``keyframes`` (sessions → keyframes and submaps), ``merge`` (:func:`merge.merge_sessions`),
``domes`` (:func:`domes.find_domes`), ``plot`` (top views).
"""
