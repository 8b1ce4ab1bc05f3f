# Context (7,): (c_x, c_y, c_z, o_red, o_blue, o_green, o_black)
# mean current [m/s] in the world frame (x east, y north, z up), magnitude 0.5 m/s;
# then a 0/1 mask of the organism types of interest.
# The train set's tasks (names and means), with the current varying within each episode:
# an Ornstein-Uhlenbeck deviation of each horizontal component, time constant tau [s],
# stationary std sigma [m/s] (reef_sb3.envs.currents.CurrentVariation).

name: reef_auv/dynamic
description: "Ours: the AUV training set's tasks with a time-varying current (Ornstein-Uhlenbeck around each task's mean, tau 30 s, sigma 0.25 m/s per horizontal component) (20 tasks)."
options:
  current_variation: {tau: 30.0, sigma: 0.25}
tasks:
  north/red:   [0, 0.5, 0, 1, 0, 0, 0]
  north/blue:  [0, 0.5, 0, 0, 1, 0, 0]
  north/green: [0, 0.5, 0, 0, 0, 1, 0]
  north/black: [0, 0.5, 0, 0, 0, 0, 1]
  east/red:    [0.5, 0, 0, 1, 0, 0, 0]
  east/blue:   [0.5, 0, 0, 0, 1, 0, 0]
  east/green:  [0.5, 0, 0, 0, 0, 1, 0]
  east/black:  [0.5, 0, 0, 0, 0, 0, 1]
  south/red:   [0, -0.5, 0, 1, 0, 0, 0]
  south/blue:  [0, -0.5, 0, 0, 1, 0, 0]
  south/green: [0, -0.5, 0, 0, 0, 1, 0]
  south/black: [0, -0.5, 0, 0, 0, 0, 1]
  west/red:    [-0.5, 0, 0, 1, 0, 0, 0]
  west/blue:   [-0.5, 0, 0, 0, 1, 0, 0]
  west/green:  [-0.5, 0, 0, 0, 0, 1, 0]
  west/black:  [-0.5, 0, 0, 0, 0, 0, 1]
  none/red:    [0, 0, 0, 1, 0, 0, 0]
  none/blue:   [0, 0, 0, 0, 1, 0, 0]
  none/green:  [0, 0, 0, 0, 0, 1, 0]
  none/black:  [0, 0, 0, 0, 0, 0, 1]
