# The view planners on the paper suite's 25 hard test scenes, 3 trials (POMDP-CNABU-View one:
# it makes no random choice), 40 actions:
# RL-CNABU-View as the paper runs it (the policy's own view every step, no repeat
# avoidance) against Random-View and POMDP-CNABU-View, at steps 10, 20 and 40. For a policy
# chosen on tasks/benchmark/val_rl_views.yaml, e.g.
#   mem eval-planning --suite tasks/benchmark/views_25.yaml --out runs/views_25 --workers 2
#   mem report --out runs/views_25
methods:
  - random-view
  - pomdp-cnabu-view
  - rl-cnabu-view
seeds: [200013, 200018, 200020, 200022, 200030, 200034, 200051, 200054, 200058, 200068,
        200085, 200089, 200092, 200107, 200114, 200127, 200136, 200146, 200148, 200156,
        200170, 200174, 200175, 200190, 200192]  # the first 25 hard test seeds
trials: 3
budget: 40
hard_scenes: true
episode:
  repeats:
    policy_samples: 0     # the paper's RL-CNABU-View: no draws instead of repeats
