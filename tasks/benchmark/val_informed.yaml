# Choosing the pushing settings on validation scenes: POMDP-CNABU-Informed against
# POMDP-CNABU-View on the first 6 hard val scenes, 40 actions, one trial (both deterministic).
# Each setting is a run of its own folder, e.g.
#   mem eval-planning --suite tasks/benchmark/val_informed.yaml --out runs/val/forget_look --workers 2
#   mem eval-planning --suite tasks/benchmark/val_informed.yaml --out runs/val/no_forget \
#       --episode.post-push-forget None --episode.no-post-push-look
methods:
  - pomdp-cnabu-view
  - pomdp-cnabu-informed
seeds: [100002, 100035, 100038, 100046, 100055, 100066]  # the first 6 hard val seeds
trials: 1
budget: 40
hard_scenes: true
