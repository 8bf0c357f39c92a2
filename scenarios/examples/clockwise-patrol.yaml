# yaml-language-server: $schema=../../schemas/scenario.schema.json
name: clockwise-patrol
description: >
  Four robots patrol clockwise (w_d < 0) around a target that drives a straight line, with
  explicit spacings of 90 degrees on a path graph.
robots:
  - {id: a, x: -4, y: 0, theta: 0}
  - {id: b, x: 0, y: -5, theta: pi/2}
  - {id: c, x: 4, y: 1, theta: pi}
  - {id: d, x: 0, y: 5, theta: -pi/2}
graph:
  edges:
    - [a, b]
    - [b, c]
    - [c, d]
target:
  trajectory:
    x: 1.0*t
    y: 0.3*t
  links:
    b: 1.0
mission:
  radius: 4.0
  angular_velocity: -1.5    # clockwise
  spacing:                  # phi_i - phi_j = delta_ij
    - [a, b, pi/2]
    - [b, c, pi/2]
    - [c, d, pi/2]
control:
  k1: 4
  k2: 5
  k3: 2
  h: {kind: atan, gain: 0.6}
estimation:
  gain: 4
  initial: [0, 0]
  velocity: {method: tracking-differentiator, speed: 100}
simulation:
  duration: 30
  dt: 0.001
  log_rate: 50
criteria:
  after: 20
  radius: 0.05
  angular_velocity: 0.05
  spacing: 0.05
  estimation: 0.01
