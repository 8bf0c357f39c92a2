# 1,000 Monte Carlo trials of the paper's case 4 (Fig. 7) from random initial poses in a
# 20 m x 20 m box around the target's start: how often do the gains of the paper meet the
# case's criteria? `escortctl sweep sweeps/case-4-poses.yaml -j 2`
base: ../scenarios/paper/case-4.yaml
trials: 1000
seed: 1
vary:
  robots: {random_box: [-10, 10, -10, 10]}
