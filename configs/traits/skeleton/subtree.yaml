# Over-skeleton for the terminal-subtree leaf rule: one light contraction step (leaves keep their extent),
# dense farthest-point nodes (30 %) and a sparse kNN graph, so the leaf-bearing twig ends are short subtrees.
down_sample: 0.001
init_contraction: 1.0
init_attraction: 0.5
max_contraction: 2048.0
max_attraction: 1024.0
amplification: null
termination_ratio: 0.003
max_iterations: 1
n_neighbors: 30
outlier_neighbors: 20
outlier_std_ratio: 2.0
normalised_diagonal: 1.6
max_points: 30000          # the voxel grows until at most this many points are contracted
fps_fraction: 0.3
fps_min: 15
knn: 10
prune_length_m: 0.0
