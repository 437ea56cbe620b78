# The shipped system on the paper suite's scenes: the view planners (Random-View,
# POMDP-CNABU-View, RL-CNABU-View) and informed pushing on the first 25 hard test scenes,
# 40 actions, every default shipped, one trial each (Random-View's views are the only
# random draws).
#   mem eval-planning --suite tasks/benchmark/shipped_25.yaml --out runs/shipped_25 --workers 2
#   mem report --out runs/shipped_25
methods:
  - random-view
  - pomdp-cnabu-view
  - rl-cnabu-view
  - pomdp-cnabu-informed
seeds: [200013, 200018, 200020, 200022, 200030, 200034, 200051, 200054, 200058, 200068,
        200085, 200089, 200092, 200107, 200114, 200127, 200136, 200146, 200148, 200156,
        200170, 200174, 200175, 200190, 200192]  # the first 25 hard test seeds
trials: 1
budget: 40
hard_scenes: true
