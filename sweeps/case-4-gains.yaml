# The issue's example: random initial poses, a random k1 and three circle radii.
base: ../scenarios/paper/case-4.yaml
trials: 300
seed: 1
vary:
  robots: {random_box: [-10, 10, -10, 10]}
  control.k1: {uniform: [2, 8]}
  mission.radius: {grid: [2, 3, 4]}
