# Choosing the observation CNABU's weights on validation scenes: POMDP-CNABU-View and
# Random-View on the first 6 hard val scenes, 40 actions (the no-drift and the
# POMDP-above-Random checks, at steps 10, 20 and 40). Each weights file is a run of its own
# folder, e.g.
#   mem eval-planning --suite tasks/benchmark/val_views.yaml --out runs/val_views/shipped --workers 2
#   mem eval-planning --suite tasks/benchmark/val_views.yaml --out runs/val_views/round1 \
#       --episode.obs-weights runs/seq1/run/weights.pt
methods:
  - random-view
  - pomdp-cnabu-view
seeds: [100002, 100035, 100038, 100046, 100055, 100066]  # the first 6 hard val seeds
trials: 1
budget: 40
hard_scenes: true
