# Context (6,): 0/1 mask over the colours in the paper's order
# (red, blue, green, yellow, purple, grey).

name: reef_grid/test
description: "Paper's Minigrid test set: unseen colours (2 tasks)."
tasks:
  blue:   [0, 1, 0, 0, 0, 0]
  purple: [0, 0, 0, 0, 1, 0]
