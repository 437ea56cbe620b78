# Planning benchmark suite for `mem eval-planning --suite tasks/planning_eval.yaml`:
# the methods of the paper's results table (those built so far) on test-split scenes.
# Keys replace the EvalPlanningConfig fields of the same name.
methods:
  - random-view
  - pomdp-cnabu-view
  - pomdp-cnabu-push
  - pomdp-cnabu-push-tof
  - pomdp-cnabu-informed
  - pomdp-cnabu-informed-uo
seeds: "200000-200005"   # test split: 200000-200999 (tasks/shelf.yaml)
budget: 40               # actions per episode (views + pushes), paper Sec. IV
