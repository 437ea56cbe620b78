# A sparser variant of tasks/shelf.yaml, for diagnostics only (not the benchmark):
# `mem eval-reveal --task tasks/shelf_sparse.yaml` asks whether pushes can reveal hidden
# objects when the board has room to push into. Only the scene distribution differs.
shelf:
  width: 0.80
  depth: 0.40
  clear_height: 0.26
  front_y: 0.70
  board_z: 0.0
  thickness: 0.02
  floor_z: -0.70
scene:
  min_objects: 10
  max_objects: 20
  coverage: [0.22, 0.27]   # vs 0.35-0.40
  min_gap: 0.005
  front_bias: 3.0
  max_attempts: 4000
  settle_steps: 60
camera:
  width: 640
  height: 480
  fov_y_deg: 58.0
  near: 0.07
  far: 1.5
splits:
  train: [0, 100000]
  val: [100000, 101000]
  test: [200000, 201000]
