# Choosing RL-CNABU-Push's settings on validation scenes: RL-CNABU-Push against RL-CNABU-View
# on the first 6 hard val scenes, 40 actions, one trial (the policy's draws are seeded by the
# episode). Each setting is a run of its own folder, e.g.
#   mem eval-planning --suite tasks/benchmark/val_rl_push.yaml --out runs/val_rl/d4 --workers 2 \
#       --episode.selector.delta-view 4
methods:
  - rl-cnabu-view
  - rl-cnabu-push
seeds: [100002, 100035, 100038, 100046, 100055, 100066]  # the first 6 hard val seeds
trials: 1
budget: 40
hard_scenes: true
