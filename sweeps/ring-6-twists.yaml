# How often does ring-6 end in a twisted state? 1,000 trials from random initial poses in a
# 20 m x 20 m box around the target's start (8, 0). A ring has one independent cycle: when
# the wrapped edge errors around it sum to a whole turn (column `twist` != 0), every e_i can
# be 0 while the spacing is wrong, an equilibrium of the wrapped law (docs/twisted-states.md).
# `escortctl sweep sweeps/ring-6-twists.yaml -j 2 --keep-logs none` (20 s on 2 cores)
base: ../scenarios/examples/ring-6.yaml
trials: 1000
seed: 1
vary:
  robots: {random_box: [-2, 18, -10, 10]}
