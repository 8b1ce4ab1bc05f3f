# Context (7,): (c_x, c_y, c_z, o_red, o_blue, o_green, o_black)
# current [m/s] in the world frame (x east, y north, z up), magnitude 0.5 m/s;
# then a 0/1 mask of the organism types of interest.

name: reef_auv/test
description: "Paper's AUV test set: currents {north_east, south_east, north_west, south_west} x one organism type, plus no current with all types (17 tasks)."
tasks:
  north_east/red:   [0.35355339, 0.35355339, 0, 1, 0, 0, 0]
  north_east/blue:  [0.35355339, 0.35355339, 0, 0, 1, 0, 0]
  north_east/green: [0.35355339, 0.35355339, 0, 0, 0, 1, 0]
  north_east/black: [0.35355339, 0.35355339, 0, 0, 0, 0, 1]
  south_east/red:   [0.35355339, -0.35355339, 0, 1, 0, 0, 0]
  south_east/blue:  [0.35355339, -0.35355339, 0, 0, 1, 0, 0]
  south_east/green: [0.35355339, -0.35355339, 0, 0, 0, 1, 0]
  south_east/black: [0.35355339, -0.35355339, 0, 0, 0, 0, 1]
  north_west/red:   [-0.35355339, 0.35355339, 0, 1, 0, 0, 0]
  north_west/blue:  [-0.35355339, 0.35355339, 0, 0, 1, 0, 0]
  north_west/green: [-0.35355339, 0.35355339, 0, 0, 0, 1, 0]
  north_west/black: [-0.35355339, 0.35355339, 0, 0, 0, 0, 1]
  south_west/red:   [-0.35355339, -0.35355339, 0, 1, 0, 0, 0]
  south_west/blue:  [-0.35355339, -0.35355339, 0, 0, 1, 0, 0]
  south_west/green: [-0.35355339, -0.35355339, 0, 0, 0, 1, 0]
  south_west/black: [-0.35355339, -0.35355339, 0, 0, 0, 0, 1]
  none/all:         [0, 0, 0, 1, 1, 1, 1]
