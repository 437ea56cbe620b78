# The paper's results (Dengler et al., Table II and Table I) by our method names, for the
# reference columns of `mem report`: 25 highly cluttered scenes x 3 trials x 40 actions.
# [mean, std]; collision_pct in %. Table II's "-" (view-only methods) are left out.
# Timings (Table I) exist for pomdp-cnabu-push and rl-cnabu-push only.
methods:
  rl-cnabu-view:
    occ_miou: [0.844, 0.001]
    sem_miou: [0.607, 0.002]
  rl-cnabu-view-privileged:
    occ_miou: [0.846, 0.001]
    sem_miou: [0.609, 0.002]
  pomdp-cnabu-view:
    occ_miou: [0.862, 0.001]
    sem_miou: [0.641, 0.001]
  random-view:
    occ_miou: [0.839, 0.002]
    sem_miou: [0.595, 0.001]
  rl-cnabu-push:            # push strategy u_s|u_o
    occ_miou: [0.846, 0.007]
    sem_miou: [0.653, 0.005]
    mad_m: [0.995, 0.049]
    num_push: [2.59, 1.24]
    collision_pct: 6.67
    view_selection_s: [0.022, 0.001]
    push_selection_s: [0.976, 0.618]
    iteration_s: [1.656, 1.117]
  pomdp-cnabu-push:         # random sampling
    occ_miou: [0.877, 0.003]
    sem_miou: [0.720, 0.019]
    mad_m: [1.927, 0.046]
    num_push: [5.25, 2.61]
    collision_pct: 25.33
    view_selection_s: [7.632, 1.892]
    push_selection_s: [31.199, 7.814]
    iteration_s: [40.093, 10.095]
  pomdp-cnabu-push-tof:     # random sampling, terminate on fall
    occ_miou: [0.832, 0.005]
    sem_miou: [0.638, 0.022]
    mad_m: [1.841, 0.033]
    num_push: [4.65, 2.50]
    collision_pct: 25.33
  pomdp-cnabu-informed:     # u_s|u_o
    occ_miou: [0.862, 0.006]
    sem_miou: [0.703, 0.015]
    mad_m: [1.056, 0.157]
    num_push: [2.61, 1.49]
    collision_pct: 6.67
  pomdp-cnabu-informed-uo:  # u_o|u_o
    occ_miou: [0.862, 0.005]
    sem_miou: [0.698, 0.012]
    mad_m: [1.060, 0.255]
    num_push: [2.91, 1.24]
    collision_pct: 9.33
