# The paper's accurate skeleton: contraction on a 8 mm voxel grid (PC-Skeletor LBC defaults otherwise).
down_sample: 0.008
init_contraction: 1.0
init_attraction: 0.5
max_contraction: 2048.0
max_attraction: 1024.0
amplification: null        # null: PC-Skeletor's "auto" schedule by point count
termination_ratio: 0.003
max_iterations: 20
n_neighbors: 30            # k-NN of each point's fan (PC-Skeletor's 30 for robust; one_ring: 16)
laplacian: robust          # robust: robust_laplacian; one_ring: Cao et al.'s fans, vectorised (traits/laplacian.py)
# one_ring (n_neighbors 16, tufted soup of the fans, non-negative weights) vs robust on the 22 truth clouds: deg3
# within 10 % 13/22 both, mean |err| 11.0 vs 11.3 %, sum within 10 % 8 vs 12/22 (13.3 vs 12.8 %), junctions
# split/false/missed 95/319/333 vs 99/316/320 of 877, heights equal, ~2x less CPU; but on the analytic tube tree
# (tests/test_skeleton.py) its junctions sit 11-12 cm up the stem from the true forks (robust: 2.7-3.4 cm): not the
# default. Rejected one_ring variants (deg3 within 10 %, mean |err|): signed weights, centre-only fans (Cao's own)
# k 10 5/22 30 %, k 12 7/22 22 %, k 16 3/22 28 %; soup + non-negative k 10 2/22 44 %, k 12 3/22 28 %.
# Why the tube tree's forks move (issue 8; tests/test_laplacian.py): after one step a 6 mm tube (5 voxels around)
# has collapsed, its fans are slivers (a neighbour near the middle of the rim edge, an angle ~ pi at the fan's own
# point); clipping the rim edge's negative weight leaves the short edges' ~ l/h ones unbalanced: |axial| / radial
# of L x on a tube shrunk to 3 % of its radius 21 (clipped) vs 0.005 (signed; robust 0.004), the diagonal of L on
# the tree after one step median 134 (robust 0.59), and the laterals retract along their axes (base 5.8 -> 18 cm
# from the stem). Fixes measured, 22 truth clouds (deg3 within 10 %, mean |err|, split/false/missed, median CPU
# ms per contracted point at load 5-15; reference, run side by side at load ~9: robust k 30 14/22, 9.1 %,
# 96/307/323, 0.364; one_ring k 16 13/22, 8.5 %, 94/312/341, 0.195): signed weights (nonnegative: false) put the tube tree's
# junctions 1.4-2.2 cm from the forks in 2 steps, but leafy clouds never reach the termination ratio (20 steps):
# 4/22, 44.6 %, 164/541/241, 0.386; signed only on edges touching a point of k-NN linearity >= 0.9 / 0.97 / 0.995:
# tube tree right, plot s05 summer deg3 77 / 63 / 71 of 53 (clipped 60); cotangents capped at 20 / 5: 6/22
# 17.7 % / 8/22 17.5 %; triangles with an angle > 170 deg weightless: 2/22, 27.2 %, 0.151; Cao's own scheme, the
# input's fans kept and only their cotangents updated (cotan_laplacian): the tube tree's ratio stops at 0.0056
# after 20 steps, deg3 1 of 3; intrinsic flips within each fan (a spoke leaves the ring) remove ~1 % of a collapsed
# tube's fan triangles and leave its axial L x as it was (likely: the slivers' long edges lie on the fan rims,
# shared with other fans, which only the global flips of robust_laplacian's tufted cover reach).
# Robust with fewer neighbours ends the contraction early (its mass falls faster; plot s05 summer 6 steps vs 9):
# n_neighbors 16 3/22, 49.8 %, 160/569/219, 0.232; 20 4/22, 31.3 %, 123/456/265, 0.264. termination_ratio 0.006:
# one step less, 4 leafy probe clouds deg3 18/25/55/35 vs 16/21/52/34 (truth 16/21/53/30): not pursued.
# Not only early: with the termination ratio lowered to keep the steps (s05 summer mass ratio of all points 0.0031
# after 9 steps at k 30, 0.0017 at k 16, 0.0018 at k 20) n_neighbors 16 / termination_ratio 0.0017 3/22, 50.6 %
# (leafy clouds +60..+95 %; steps per cloud within +-2 of k 30's), 20 / 0.002 5/22, 29.3 %, 118/464/279: the
# small-k Laplacian itself over-branches the leaves (2026-12-14; CPU per step there 0.66 / 0.80 vs 0.96 s).
# Where the robust default's CPU goes (benchmarks/traits.py speed, 1 m synthetic sapling): 1e5 points, 17.5k
# contracted, 8 steps, 0.339 ms per contracted point, builds 84 %, solves 11 %; 1e6 points, 21.3k contracted,
# 0.378 ms, builds 73 %, solves 11 %; with the one-key voxel_down_sample (same means, 1.2 -> 0.14 s CPU on 1e6
# points) 1e6 0.358 ms (builds 83 %, solves 12 %), 1e5 0.377 ms (load 9-12; one_ring k 16: 0.224 / 0.207 ms).
# robust_laplacian's build (~25 us per point at k 16 or 30) is the floor. The solve (SuperLU ~3 us per point,
# 90 % of it the factorisation): Jacobi-preconditioned CG warm-started at P^t needs 2100 iterations per column
# on the input cloud and > 5000 after 3 steps (plot s05 summer; 56-78 s against 0.04-0.12 s): the direct solve stays.
outlier_neighbors: 20
outlier_std_ratio: 2.0
normalised_diagonal: 1.6   # the cloud is scaled to this bounding-box diagonal before contracting
max_points: 200000         # the voxel grows until at most this many points are contracted
linear_freeze: 0.9         # input points with k-NN linearity l1/(l1+l2+l3) >= this are already skeleton: kept in place
linear_neighbors: 10
max_sheets: 0.225          # a cloud with < 22.5 % sheet points (planarity > 0.5) has no broad leaves (leafy broadleaf
bare_freeze: 0.7           # 28-47 %, conifer 13-15 %, bare 11-21 %): there every point with sigma >= 0.7 is frozen
# max_sheets: midway between the fit clouds' 0.17 (plotw s03 winter) and 0.28 (plotw s01 summer); bare_freeze 0.7
# vs 0.8 on plotw winter s01, s03: 13/15 vs 8/15, 28/30 vs 23/30. Fit: plotw summer + winter s01, s03
min_curves: 0.2            # ... and only if >= 20 % of its points reach sigma >= 0.7: a NeRF export has no sheets either
# (3-6 %) but only 3-11 % such points (the demo's 4 exports at fresh-clone 7af5eb4), conifer 29-32 %, bare 48-63 %;
# without this gate the demo NeRF clouds' deg3 went 62 -> 314 (s01-07, truth 30) and 43 -> 341 (s02-08, truth 45)
stall_ratio: null          # speed option, off: stop once the mass ratio fell < this share over stall_window steps
stall_window: 3
# Only bare/conifer clouds stall (ratio levels off at 0.1-0.3 with most points frozen; leafy clouds reach 0.003 in
# 9-11 steps, unchanged). 22 truth clouds: deg3 13/22 within 10 % at every setting, mean |err| 11.3 % (off) ->
# 11.5 % (0.01) / 11.6 % (0.02) / 13.5 % (0.05); the 8 bare/conifer clouds 7.85 -> 5.97 s CPU (0.01) but plotw s06
# winter deg3 84 -> 80 of 95; median ms per contracted point unchanged (leafy). Reusing L^t, M^t for 2 steps:
# s05 summer deg3 52 -> 35 of 53; L on cell means (merged points) never reaches the termination ratio.
tiles: 1                   # speed option, off: build L^t on this many slabs, all but one in forked processes
tile_rings: 3              # slab margin: k-NN graph steps (2: rows at the cut off by up to 36 %; 3: < 1e-3)
tile_min_points: 2500      # ... only where every slab gets this many points (smaller: +20..+100 % CPU, no gain)
point_order: input         # order of the points handed to the build: input (the voxel grid's), morton, random
order_seed: 0              # (random: a permutation seeded by this + the point count)
# The build is not invariant to the order of the points (ties among the fans and flips of a collapsing cloud), and
# the order alone moves the benchmark by more than HEAD's margins (2026-12-14, 22 truth clouds: deg3 within 10 %,
# mean |err|, split/false/missed; seed 7 plot deg3 within 10 %, mean |err|): input 14/22, 8.7 %, 96/307/325;
# 8/18, 14.6 % | random order_seed 1 / 2 / 3 15/22, 11.7 %, 111/296/319 / 13/22, 11.0 %, 96/302/308 / 15/22,
# 10.8 %, 94/313/319; 7/18 (15.1 %) / 7/18 (14.5 %) / 7/18 (14.9 %) | morton 12/22, 13.0 %, 116/323/337; 5/18, 13.9 %
# | morton with the axes interleaved z, x, y 15/22, 9.1 %, 103/323/331; 6/18, 14.8 %. The constants were fitted
# under the input order: its 8.7 % is below all 5 other orders' 9.1-13.0 %, its 8/18 above their 5-7/18. morton
# (points along a Z-curve, neighbours close in memory) costs 12 % less CPU per point and step (median of 4 leafy
# clouds x 2 runs, -7..-29 %; random +18 %), 22 clouds median 0.352 vs 0.435 ms CPU per contracted point, 58 vs
# 78 s in all (same load ~1.2): not the default while its one draw is below the input order's.
# 22 truth clouds, contraction only, tiles 2 vs 1 (same code; load 16-19 on the 2 cores): the 11 clouds >= 5000
# contracted points are tiled; deg3 13/22 within 10 % both, mean |err| 11.3 % both (sum 13.2 vs 12.8 %); per
# cloud -4..+4, the build's own noise (it is not invariant to the point order on a collapsing cloud: the same
# points permuted gave 52/49/50 of 50 for demo s02 summer, 43/41/46 of 48 for plot s05 late summer). CPU of
# main + worker per contracted point median 0.443 vs 0.422 ms (the 31-NN query for the margins ~15 % of a
# build, margins 2-14 % of the points); main process alone 0.302 vs 0.422 ms (-28..-40 % on the tiled clouds):
# the wall time with an idle second core. On this loaded machine the wall time did not improve (1.25 vs 1.29).
# Again 2026-12-14 (benchmarks/skeleton.py, CPU now main + workers, and wall), back to back: 22 clouds tiles 2 vs 1
# 14/22, 8.8 % vs 8.7 %, 99/307/321 vs 96/307/325; seed 7 plot 9/18 vs 8/18 (15.1 vs 14.6 %); median CPU per
# contracted point 0.526 vs 0.435 ms (+21 %), wall 0.415 vs 0.433 (22 clouds, 65 vs 77 s in all, load ~1.2); seed 7
# at load 0.5-0.9: wall 0.317 vs 0.281, 36.5 vs 34.6 s. One build of plot s06 summer (31.8k points) on a kept pool:
# 0.49-0.58 vs 0.77-0.83 s wall; in the contraction each step 0.47-0.56 s when the second core is free, 0.86-1.07 s
# when another process holds it (one piece 0.71-1.05 s). The gain needs an idle second core; with JAX loaded
# (a pipeline run after the NeRF stages) the slabs run one after another in-process: their extra CPU without the
# parallel part. Still off.
# Amplification 5 / 10 instead of auto (2 below 10k points): 262 / 257 builds vs 273, deg3 8/22 (17.6 %) / 7/22
# (19.8 %): rejected. Converged points (moved < 0.1 voxel) as fixed rows: with the 3-ring margin the build still
# covers 84-99 % of the points (plot s05 summer): not pursued.
node_voxels: 1.5           # skeleton nodes: contracted points averaged on a grid of 1.5 x the voxel (12 mm)
fps_fraction: 0.1          # (node_voxels: null -> PC-Skeletor's farthest-point samples, this share of the points)
fps_min: 15
knn: 15                    # MST over the k-nearest-neighbour graph of the nodes
join_voxels: 2.0           # junctions within 2 x the voxel (16 mm) along the tree are one bifurcation
# 2026-12-25, deg3 within 10 % on plotw+demo / plot seed 7 / seed 11 (58 clouds, 15 + 13 + 11 = 39 here): 3 voxels
# 12 + 15 + 14 = 41 (the conifer 2/9 -> 6/9: its whorls split along the stem, but the 0.5-0.75 m saplings' close
# junctions merge: plotw 15 -> 12/22); twice each node's median input radius as its join 6 + 7 + 4 (a leafy crown's
# input radius is its leaf envelope): neither adopted.
spur_leaf_share: 0.9       # on a cloud of curves (>= min_curves frozen: bare, needled) twigs shorter than
spur_max_voxels: 8         # 8 voxels (6.4 cm) whose every node stands for > 90 % leaf points (traits' wood model)
# are pruned: the conifer's needle spurs. 0.9 a priori (0.7: same fit cloud, 0.5: -1 true junction on 2 bare
# clouds). 22 truth clouds: deg3 13/22 within 10 % (=), mean |err| 11.3 -> 10.4 %, junctions split/false/missed
# 99/316/320 -> 98/312/320 (conifer 13/32/12 -> 12/28/12, nothing else moves); conifer deg3 +50/+39/+19 ->
# +42/+32/+12 %, its sum +2/+2/-14 -> -7/-4/-21 %: the sum was right by false spurs cancelling missed tips.
# Uncapped: 10.3 %, 98/311/320, but the real AdTree trees 174 -> 130, 136 -> 120 (the model calls 27-42 % of
# their crown points leaf; no truth): capped at 5 or 8 voxels they are unchanged, the synthetic gain stays.
# Ungated (leafy broadleaf too) 3/22, 38 %: leafy twigs are leaf-only nodes. Figures above with the wood model
# mixed_flow_extent; with the traits default mixed_flow_extent_winter and its expected-count threshold (d2de3a9):
# 14/22, 9.1 %, 96/307/323 (conifer 10/23/15; deg3 +31/+21/+8 %, sum -12/-9/-30 %; sum within 10 % 12 -> 11/22).
# Skeleton edges joining two truth branches (benchmark "bridge") 308 -> 304: the bridges are not what this fixes.
# Measured and rejected on the same benchmark (mean |deg3 err|, split/false/missed):
# Cao's connectivity surgery (edges only where the input points behind two nodes are kNN neighbours, 8 within
# 2 voxels) 15.3 %, 110/332/306; 3 voxels 13.5 %, 110/324/310; edges needing input points within 1-2 voxels
# of their midpoints 20-43 %, more false (stem axes lie a radius from any point); twigs shorter than 0.75-2 x
# the junction's envelope radius 16.5-38 %; laterals re-hung where their fitted axis meets the parent
# 10.9 %, 96/307/324 (noise); node grid 1.0 / 2.0 voxels 14.6 / 13.6 %; knn 6 / 30 12.0 / 11.3 %.
leafoff_share: 0.1         # a cloud whose leaf mask (the traits' wood model) marks < 10 % of its points is leaf-off
leafoff_min_curves: 0.4    # (bare winter 0.3-1.1 %, conifer 28-36 %, leafy 76-89 %); if >= 40 % of its points reach
leafoff_neighbors: 7       # sigma >= bare_freeze (thin twigs; bare saplings 42-64 %, the analytic tube tree 2-27 %),
leafoff_prune_max_m: 0.035 # every point with sigma >= bare_freeze over 7 neighbours is frozen (no sheet test), twigs
#                            pruned at <= 3.5 cm
# Why (measure.leaf_off_cloud): a leaf-off cloud's last twigs are chains of 5-8 voxels; 10 neighbours reach into the
# parent, the twig's linearity drops under bare_freeze and it contracts into the parent; no leaves, no leaf spurs, so
# the height-scaled length (5 cm at 2.5 m) cuts real twigs (plot seed 7 s06 winter: 15 of its 27 missed junctions
# were pruned 4-6 cm twigs, 6 more lost in the contraction). The sheet test (max_sheets) misreads some bare clouds
# (a generated 1.6 m one: 24.9 % "sheets" at 10 neighbours): the mask decides instead. Bare broadleaf winter clouds,
# deg3 within 10 % (2026-12-25, benchmarks/skeleton.py; chosen on plotw and seed 7, seed 11 held out): plotw 3/5 ->
# 4/5, seed 7 1/5 -> 5/5, seed 11 1/5 -> 4/5 (all clouds 14/22 -> 15/22, 9/18 -> 13/18, 8/18 -> 11/18; no leafy or
# conifer cloud moves). Rejected: 7 neighbours on every cloud (leafy +22..+88 %); 6 (bare plotw 4/5, seed 7 3/5);
# 8 (3/5, 2/5); 7 without the cap (3/5, 4/5); the cap alone (4/5; seed 7 s06 72 -> 81 of 95).
wood_contraction: false    # true: contract the wood points only (the traits' wood model's ~leaf mask) ...
wood_leaf_share: 0.5       # ... of a cloud whose points are >= 50 % leaf (leafy broadleaf 77-88 %, conifer ~30 %,
wood_prune_height_fraction: 0.0125  # bare ~0, real AdTree/TLS trees 16-35 %), then prune at 0.0125 x the height
# Why: the leaves around a branch are in its Laplacian, so the leafy crown contracts to the leaf envelope (nodes a
# median 2.1 cm off the truth axes). Wood only, benchmarks/skeleton.py on the 22 truth clouds with the model's mask
# (before: 14/22 within 10 %, mean |err| 9.1 %, split/false/missed 96/307/323): wood pruning fraction 0.02 (as
# now) 4/22, 23.5 %, 74/75/258 (every junction error down, but twigs without their leaf envelope are shorter: an
# undercount); 0.015 8/22, 15.7 %, 85/117/211; 0.0125 14/22, 11.1 %, 96/143/196 (sum within 10 % 11 -> 12/22);
# 0.01 12/22, 11.4 %, 118/176/173. Fit clouds (8) within 10 % / mean |err| / split+false+missed: 0.01 5/8 9.5 %
# 165, 0.0125 4/8 11.1 % 154, 0.015 1/8 18.8 % 150 (before 5/8 9.7 % 265): 0.0125, the fewest errors that keeps the
# count. Held out, a new plot (sapling-jax synth preset=plot seed=7, 18 clouds): before 8/18, 15.3 %, 94/210/256;
# wood only 3/18, 18.7 %, 96/74/200: false junctions -65 % but the leafy clouds undercount by 15-27 % (junctions
# displaced 4-10 cm where the mask leaves a gap at a fork). With the truth leaf labels instead of the model's
# (upper bound, same 0.0125): 22 clouds 16/22, 9.3 %, 54/99/141; seed 7 8/18, 12.0 %, 77/58/148 (sum within 10 %
# 5 -> 11/18): every column better on both plots. So the contraction change is right, the model's mask (wood
# recall 77-93 %, precision 75-86 % on the leafy truth clouds) is not good enough yet: off by default. The gap-closing
# model mixed_flow_extent_winter + gap_closing as the mask: 8/22, 14.3 %, 92/127/213; seed 7 5/18, 17.4 %, 92/79/185.
# The figures above are with the wood model mixed_flow_extent_winter. With the traits' new default
# mixed_flow_extent_winter_path (0de2a23; before: 22 clouds 14/22, 8.7 %, 96/307/325; seed 7 8/18, 14.6 %,
# 93/209/258): 14/22, 10.6 %, 101/134/194 (fit 5/8 8.6 %, sum within 10 % 10 -> 11/22); seed 7 6/18, 17.3 %,
# 99/87/185 (sum within 10 % 5 -> 7/18): still fewer right counts on the held-out plot, so still off. A fixed
# P(wood) threshold 0.2 / 0.3 for that model's mask (more wood recall, less precision): 6/22, 165/234/156 /
# 124/201/170.
# Conifers are gated out: their needles are ~30 % "leaf"; dropping them lost needled twigs (deg3 17, 30, 13 of 26,
# 28, 26; before 34, 34, 28). Rejected: the wood mask grown 8 / 16 mm into the leaves (closing short gaps) 12/22,
# 120/192/169 / 10/22, 123/162/207; join_voxels 3 with it 10/22, 75/136/198 (close true forks merged).
# Speed: 5-14x fewer contracted points on leafy clouds (plotw s06 summer 31768 -> 5734); 22 clouds median 0.193 ->
# 0.066-0.073 ms CPU per input point, 0.336 -> ~0.53 ms per contracted point without the leaf mask (which the traits
# stage computes anyway; 9.3 of 33-35 s CPU). Real trees (no truth): their model leaf share is 16-35 %, so they are
# unchanged (AdTree 174, 137; pytlidar 108; TreeLS pine 234). The demo NeRF exports (leaf share 73-84 %) are not:
# s01-07 30 -> 131 (truth 30), s02-08 53 -> 36 (truth 45) with the _path model, 146 and 318 with the previous
# one: a NeRF export's "wood" is noisy surface fragments. Turning the option on needs a gate for those.
prune_max_m: null          # cap on the height-scaled pruning length (null: none)
# Bare plotw s06 winter (2.5 m, 5 cm pruning) misses 21 of 95 junctions: 11 of them are 4-7 cm twigs (r 2 mm) pruned,
# the rest longer branches' forks displaced 4-11 cm. Capped at 4 cm: s06 winter 84 -> 90/95 (missed 21 -> 16, nothing
# else moves; with wood_contraction on: 15/22, 10.8 %, 97/143/191); 3 cm 15/22, 10.4 %, 101/154/186. Not the
# default: the real trees (no truth) at 3 cm go AdTree 174 -> 556, 137 -> 385, pytlidar (12.9 m) 108 -> 248, TreeLS
# pine (20 m) 234 -> 2487, and the value was read off a held-out cloud (the fit clouds' pruning stays under it).
prune_length_m: height     # twigs shorter than prune_height_fraction x the sapling's height are pruned
# freeze on/off, node grid (12/16 mm vs FPS), join (0/16 mm) and this fraction were chosen together on the synthetic
# plot's 6 summer clouds (0.54-2.55 m, one conifer) only; tau 0.9 a priori (0.8 also freezes leaf points: +106..+161 %
# on plot s01-s03 summer). Reported on the other 16 truth clouds by benchmarks/skeleton.py
prune_height_fraction: 0.02
prune_voxels: 4.0          # prune_length_m: auto -> this x the contraction voxel (3.2 cm)
