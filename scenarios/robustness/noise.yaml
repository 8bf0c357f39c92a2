# yaml-language-server: $schema=../../schemas/scenario.schema.json
name: noise
description: >
  Paper case 4 with noisy sensing: each robot's own position (2 cm) and heading (0.01 rad), and the linked robot's measurement of the target (5 cm).
params:                     # named constants usable in every expression
  speed: 0.4
robots:                     # paper Section V; x, y in m, theta in rad
  - {id: r1, x: -2, y: -6, theta: pi/2}
  - {id: r2, x: -5, y: -2, theta: pi/2}
  - {id: r3, x: -3, y: -8, theta: -pi/2}
graph:                      # undirected, symmetric weights a_ij = a_ji (default weight 1)
  edges:
    - [r1, r2]
    - [r2, r3]
target:
  trajectory:               # expressions of t (s), in m
    x: 5*sin(speed*t - pi/8)
    y: 3 - 0.7*tanh(-0.3*t)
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
  initial: [0, 0]           # every robot's initial estimate q_it(0)
  velocity:
    method: tracking-differentiator
    speed: 100              # gamma in (8)
simulation:
  duration: 20              # s
  dt: 0.001                 # s
  log_rate: 50              # Hz
criteria:                   # tolerances chosen from measured runs (see the comments)
  after: 10
  radius: 0.05              # measured worst 0.015 m
  angular_velocity: 0.25    # measured worst 0.177 rad/s at every step (0.156 at 50 Hz): noise jitters the turns
  spacing: 0.05             # measured worst 0.0061 rad
  estimation: 0.03          # measured worst 0.0094 m
disturbances:
  seed: 3
  position_noise: 0.02      # m
  heading_noise: 0.01       # rad
  target_noise: 0.05        # m
