name: reef_auv/dynamic
description: 'Ours: the AUV training set''s tasks with a time-varying current (Ornstein-Uhlenbeck
  around each task''s mean, tau 30 s, sigma 0.25 m/s per horizontal component) (20
  tasks).'
options:
  current_variation: {tau: 30.0, sigma: 0.25}
tasks:
  north/red: [0.0, 0.5, 0.0, 1.0, 0.0, 0.0, 0.0]
  north/blue: [0.0, 0.5, 0.0, 0.0, 1.0, 0.0, 0.0]
  north/green: [0.0, 0.5, 0.0, 0.0, 0.0, 1.0, 0.0]
  north/black: [0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 1.0]
  east/red: [0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
  east/blue: [0.5, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0]
  east/green: [0.5, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]
  east/black: [0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
  south/red: [0.0, -0.5, 0.0, 1.0, 0.0, 0.0, 0.0]
  south/blue: [0.0, -0.5, 0.0, 0.0, 1.0, 0.0, 0.0]
  south/green: [0.0, -0.5, 0.0, 0.0, 0.0, 1.0, 0.0]
  south/black: [0.0, -0.5, 0.0, 0.0, 0.0, 0.0, 1.0]
  west/red: [-0.5, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
  west/blue: [-0.5, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0]
  west/green: [-0.5, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]
  west/black: [-0.5, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
  none/red: [0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
  none/blue: [0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0]
  none/green: [0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0]
  none/black: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
