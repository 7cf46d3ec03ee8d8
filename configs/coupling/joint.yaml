# Joint coupling (issue 7): learn S = T_M_F (from the Umeyama init) and per-frame corrections δ_k with the NeRF,
# tied to the SLAM camera poses. Keys are sapling_jax.coupling.CouplingConfig's.
mode: joint              # loose | joint | slam_only
learn_sim3: true         # optimise S (joint only)
learn_delta: true        # optimise δ_k (joint, slam_only)
tie_weight: 1.0e-3       # w_tie · mean_k ρ(‖log((S z_k δ_k)^{-1} y_k)‖²_Σ)
prior_weight: 1.0e-3     # w_prior · mean_k ‖δ_k / σ_δ‖²
kernel: huber            # l2 | huber | cauchy, on the Mahalanobis distance
kernel_scale: 2.0        # kernel threshold c in σ units
slam_sigma_t_m: 0.01     # SLAM camera-pose std (default Σ; a per-frame (N, 6) array overrides it)
slam_sigma_r_deg: 0.3
delta_sigma_t_m: 0.0056  # prior std of the corrections δ_k = the SfM's per-frame accuracy, per axis: our COLMAP on
delta_sigma_r_deg: 0.14  #   the demo domes, after the best Sim(3) to truth, centre RMSE 0.97 cm (0.56 cm per axis) and
                         #   rotation RMS 0.25° (0.14° per axis) over 4 domes (ablation noise level `colmap`)
lr_sim3: 3.0e-3          # Adam on (log_s, phi, tau) of S, exponential decay to lr_sim3_final
lr_sim3_final: 1.0e-4
lr_delta: 1.0e-3         # Adam on δ_k (BARF-like 1e-3 → 1e-5)
lr_delta_final: 1.0e-5
delay_frac: 0.1          # pose updates wait this fraction of training (the field forms first)
c2f_start_frac: 0.0      # BARF coarse-to-fine: hash level l fades in while training progress passes
c2f_end_frac: 0.4        #   start + (end - start)·[l, l+1]/L (all levels from c2f_end_frac on); end <= start: off
max_steps: ${oc.select:train.max_steps,2000}  # the train stage always sets train.max_steps
