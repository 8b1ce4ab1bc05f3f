# Context (6,): 0/1 mask over the colours in the paper's order
# (red, blue, green, yellow, purple, grey).

name: reef_grid/train
description: "Paper's Minigrid training set: one colour of interest (4 tasks)."
tasks:
  red:    [1, 0, 0, 0, 0, 0]
  green:  [0, 0, 1, 0, 0, 0]
  yellow: [0, 0, 0, 1, 0, 0]
  grey:   [0, 0, 0, 0, 0, 1]
