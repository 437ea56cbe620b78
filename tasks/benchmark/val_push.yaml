# Choosing the post-push belief on validation scenes: POMDP-CNABU-Informed on the first 6 hard
# val scenes, 40 actions, one trial (deterministic); POMDP-CNABU-View's row is val_views'.
# Each setting is a run of its own folder, e.g.
#   mem eval-planning --suite tasks/benchmark/val_push.yaml --out runs/val_push/gated
#   mem eval-planning --suite tasks/benchmark/val_push.yaml --out runs/val_push/rollout \
#       --episode.post-push-belief rollout
methods:
  - pomdp-cnabu-informed
seeds: [100002, 100035, 100038, 100046, 100055, 100066]  # the first 6 hard val seeds
trials: 1
budget: 40
hard_scenes: true
