# Choosing a view policy (a `mem train-nbv` checkpoint) on validation scenes: RL-CNABU-View
# as the paper runs it (no repeat avoidance) and Random-View on the first 14 hard val
# scenes, 40 actions, 3 trials (Random-View's draws differ by trial). Each policy file is a
# run of its own folder, e.g.
#   mem eval-planning --suite tasks/benchmark/val_rl_views.yaml --out runs/val_rl_views/s10000 \
#       --workers 2 --episode.policy runs/sac/checkpoint_10000.zip
methods:
  - random-view
  - rl-cnabu-view
seeds: [100002, 100035, 100038, 100046, 100055, 100066, 100072, 100087, 100103, 100126,
        100129, 100131, 100135, 100137]  # the first 14 hard val seeds
trials: 3
budget: 40
hard_scenes: true
episode:
  repeats:
    policy_samples: 0
