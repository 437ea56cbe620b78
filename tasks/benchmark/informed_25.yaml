# Does pushing pay on the paper suite's scenes: POMDP-CNABU-Informed against
# POMDP-CNABU-View on the first 25 hard test scenes, 40 actions, every default shipped.
# Both methods are deterministic, so one trial each.
#   mem eval-planning --suite tasks/benchmark/informed_25.yaml --out runs/informed_25 --workers 2
#   mem report --out runs/informed_25
methods:
  - pomdp-cnabu-view
  - pomdp-cnabu-informed
seeds: [200013, 200018, 200020, 200022, 200030, 200034, 200051, 200054, 200058, 200068,
        200085, 200089, 200092, 200107, 200114, 200127, 200136, 200146, 200148, 200156,
        200170, 200174, 200175, 200190, 200192]  # the first 25 hard test seeds
trials: 1
budget: 40
hard_scenes: true
