# expect: 7: params.speed: `scale`: unknown name; allowed names are pi, e, deg
# yaml-language-server: $schema=../../schemas/scenario.schema.json
name: paper-case-4
description: >
  Target with time-varying velocity, nonzero initial headings (paper Fig. 7).
params:                     # named constants usable in every expression
  speed: 0.4*scale
robots:                     # ids are unique strings; x, y in m, theta in rad
  - {id: r1, x: -2, y: -6, theta: pi/2}
  - {id: r2, x: -5, y: -2, theta: pi/2}
  - {id: r3, x: -3, y: -8, theta: -pi/2}
graph:                      # undirected, symmetric weights a_ij = a_ji (default weight 1)
  edges:
    - [r1, r2]
    - [r2, r3, 1.0]
target:
  trajectory:               # expressions of t (s), in m
    x: 5*sin(speed*t - pi/8)
    y: 3 - 0.7*tanh(-0.3*t)
  links:                    # a_i0 > 0: the robots that receive the target's state
    r1: 1.0
mission:
  radius: 3.0               # R (m)
  angular_velocity: 2.5     # w_d (rad/s), positive = counter-clockwise
  spacing: even             # or a list of [i, j, delta_ij] for every graph edge
control:
  k1: 5
  k2: 5
  k3: 2
  h: {kind: tanh, gain: 0.8}      # h(e) = gain * tanh(e)
estimation:
  gain: 5                   # Gamma_i = gain * I2 in (5)
  initial: [0, 0]           # every robot's initial estimate of the target position
  velocity:
    method: tracking-differentiator   # or `estimator` (q_it-dot from (5)) or `exact` (oracle)
    speed: 100              # gamma in (8)
simulation:
  duration: 20              # s
  dt: 0.001                 # s
  log_rate: 50              # Hz written to the log
criteria:                   # every tolerance must hold from `after` to the end
  after: 10
  radius: 0.05              # m,     |r_i - R|                     (15)
  angular_velocity: 0.05    # rad/s, |phi_i-dot - w_d|             (16)
  spacing: 0.05             # rad,   |wrap(phi_i - phi_j - delta_ij)| on every edge (17)
  estimation: 0.01          # m,     ||q_it - q_t||
