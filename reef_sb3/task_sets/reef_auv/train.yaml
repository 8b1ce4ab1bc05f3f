# Context (7,): (c_x, c_y, c_z, o_red, o_blue, o_green, o_black)
# current [m/s] in the world frame (x east, y north, z up), magnitude 0.5 m/s;
# then a 0/1 mask of the organism types of interest.

name: reef_auv/train
description: "Paper's AUV training set: currents {north, east, south, west, none} x one organism type (20 tasks)."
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
