# The paper's accurate skeleton: contraction on a 8 mm voxel grid (PC-Skeletor LBC defaults otherwise).
down_sample: 0.008
init_contraction: 1.0
init_attraction: 0.5
max_contraction: 2048.0
max_attraction: 1024.0
amplification: null        # null: PC-Skeletor's "auto" schedule by point count
termination_ratio: 0.003
max_iterations: 20
n_neighbors: 30
outlier_neighbors: 20
outlier_std_ratio: 2.0
normalised_diagonal: 1.6   # the cloud is scaled to this bounding-box diagonal before contracting
max_points: 200000         # the voxel grows until at most this many points are contracted
fps_fraction: 0.1          # skeleton nodes: farthest-point samples of the contracted cloud
fps_min: 15
knn: 15                    # MST over the k-nearest-neighbour graph of the nodes
prune_length_m: height     # twigs shorter than prune_height_fraction x the sapling's height are pruned
prune_height_fraction: 0.031  # calibrated on the demo world's s01 (0.80-0.84 m: truth 26/30 bifurcations)
prune_voxels: 4.0          # prune_length_m: auto -> this x the contraction voxel (the previous default, 3.2 cm)
