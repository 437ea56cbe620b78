# MEM-Shelf-v1 task spec: world geometry, scene distribution, wrist camera, seed splits.
# Loaded into mem_maniskill.envs.config.ShelfTaskConfig (every key is a field there).
shelf:
  width: 0.80          # clear width (m), centred on x = 0
  depth: 0.40          # clear depth (m)
  clear_height: 0.26   # board to board above (m)
  front_y: 0.70        # open front edge, 0.70 m from the robot base along +y
  board_z: 0.0
  thickness: 0.02
  floor_z: -0.70
  views:               # the fixed view set around the compartment
    radius: 0.45       # arc of positions around the compartment centre (m)
    arc_deg: 40.0      # +- this around straight in
    heights: [0.06, 0.26]  # camera heights above the board (m), `rows` of them
    rows: 10
    cols: 10           # positions along the arc
    target_x: 0.3      # side targets at +- this fraction of the width
    target_height: 0.08
scene:
  min_objects: 15
  max_objects: 30
  coverage: [0.35, 0.40]   # fraction of board area covered by footprints
  min_gap: 0.005
  front_bias: 3.0          # large items to the front, small ones to the back
  large_front_half: false  # true: large items only in the front half (hard rule)
  scale_xy: [0.8, 1.2]     # per-instance x and y scale of the class's parts
  scale_z: [0.9, 1.0]      # per-instance height scale
  min_hidden_objects: 4    # hard scene: >= this many objects no fixed view sees at all
  max_attempts: 4000
  settle_steps: 60
camera:
  width: 640
  height: 480
  fov_y_deg: 58.0
  near: 0.07
  far: 1.5
physics:              # objects' contact material; what counts as a fall or a tip (`fail`)
  static_friction: 0.6
  dynamic_friction: 0.5
  restitution: 0.0
  fall_depth: 0.02     # centre this far below the board's top (m), or off the board: fell
  tip_deg: 45.0        # up axis tilted more than this: tipped
splits:               # [start, end) seed ranges, disjoint
  train: [0, 100000]
  val: [100000, 101000]
  test: [200000, 201000]
