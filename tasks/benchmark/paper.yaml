# The paper's benchmark (Table II, Table I, Fig. 4): every method row of the registry on the
# first 25 hard test-split scenes, 3 trials each (POMDP-CNABU-View one: it makes no random
# choice), 40 actions, the paper's constants.
#   mem eval-planning --suite tasks/benchmark/paper.yaml --out runs/paper [--ray auto]
# 625 episodes x 40 actions: a night on 2 CPU cores, minutes on a cluster.
# Keys: methods, seeds ('A-B', 'A,B' or a list), trials, budget, hard_scenes, episode
# (EpisodeConfig fields). The RL rows' training constants (N_hist, theta_sem, theta_occ,
# gamma_p, gamma_e, theta_p, theta_e, w1, w2) belong to their training, not to this file.
methods:
  - rl-cnabu-view
  - rl-cnabu-view-privileged
  - random-view
  - pomdp-cnabu-view
  - pomdp-cnabu-push
  - pomdp-cnabu-push-tof
  - pomdp-cnabu-informed
  - pomdp-cnabu-informed-uo
  - rl-cnabu-push
seeds: [200013, 200018, 200020, 200022, 200030, 200034, 200051, 200054, 200058, 200068,
        200085, 200089, 200092, 200107, 200114, 200127, 200136, 200146, 200148, 200156,
        200170, 200174, 200175, 200190, 200192]  # the first 25 hard test seeds (mem scenes-hard --split test --n 25)
trials: 3
budget: 40                # actions per episode (views + pushes)
hard_scenes: true         # every seed must pass the hardness filter
episode:
  completion: 0.99        # no more pushes once 99 % of the map is certain (paper: 95 % -> 99 %)
  selector:
    delta_view: 2.0       # Delta_view: a push must promise this times the next-best view's gain
    gains: policy         # RL-CNABU-Push: both gains from the policy's views (paper); fixed: the fixed set's best
  informed:
    certain_threshold: 0.1   # semantic-uncertainty threshold of the push targets
    max_targets: 5           # at most 5 push targets
    sector_deg: 30.0         # 30 deg push sectors
    k: [2.0, 3.0, 4.0, 5.0]  # corridor weights k1..k4
