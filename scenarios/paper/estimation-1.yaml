# yaml-language-server: $schema=../../schemas/scenario.schema.json
name: paper-estimation-1
description: >
  Estimator test (i): target at constant velocity q_t = [2t, 0.5t] (paper Fig. 3a).
robots:                     # paper Section V; x, y in m, theta in rad
  - {id: r1, x: -2, y: -6, theta: 0}
  - {id: r2, x: -5, y: -2, theta: 0}
  - {id: r3, x: -3, y: -8, theta: 0}
graph:                      # undirected, symmetric weights a_ij = a_ji (default weight 1)
  edges:
    - [r1, r2]
    - [r2, r3]
target:
  trajectory:               # expressions of t (s), in m
    x: 2*t
    y: 0.5*t
  links:                    # a_i0 > 0: the robots that receive the target's state
    r1: 1.0
mission:
  radius: 3.0               # R (m)
  angular_velocity: 2.5     # w_d (rad/s), positive = counter-clockwise
  spacing: even             # delta_12 = delta_23 = 2*pi/3
control:
  k1: 5
  k2: 5
  k3: 2
  h: {kind: tanh, gain: 0.8}      # h(e) = 0.8 tanh(e)
estimation:
  gain: 5                   # Gamma_i = 5 I2 in (5); the paper does not give it
  initial: [-3, -5]         # every robot's q_it(0), near the team's centroid: the paper gives
                            # none, and at the target's start [0, 0] Fig. 3a would be all 0
  velocity:
    method: tracking-differentiator
    speed: 100              # gamma in (8)
simulation:
  duration: 20              # s
  dt: 0.001                 # s
  log_rate: 50              # Hz
criteria:                   # every tolerance must hold from `after` to the end
  after: 10
  estimation: 0.01          # m,     ||q_it - q_t||
