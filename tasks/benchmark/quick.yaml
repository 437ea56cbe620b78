# A quick look at the benchmark (about 1 CPU-hour on 2 cores): the main methods on 6 hard
# test-split scenes, 1 trial, 20 actions; episode settings at their defaults (the paper's
# constants, as tasks/benchmark/paper.yaml pins them).
#   mem eval-planning --suite tasks/benchmark/quick.yaml --out runs/quick [--workers 2 | --ray auto]
methods:
  - random-view
  - pomdp-cnabu-view
  - pomdp-cnabu-push
  - pomdp-cnabu-informed
seeds: [200013, 200018, 200020, 200022, 200030, 200034]  # the first 6 hard test seeds
trials: 1
budget: 20
hard_scenes: true
