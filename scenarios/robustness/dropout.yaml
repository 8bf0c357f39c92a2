# yaml-language-server: $schema=../../schemas/scenario.schema.json
name: dropout
description: >
  Four robots on a path graph escort the paper's case-4 target; r4 fails at t = 12 s. Its
  links are cut and the three survivors re-space evenly (120 degrees apart).
params:
  speed: 0.4
robots:
  - {id: r1, x: -2, y: -6, theta: pi/2}
  - {id: r2, x: -5, y: -2, theta: pi/2}
  - {id: r3, x: -3, y: -8, theta: -pi/2}
  - {id: r4, x: 2, y: -5, theta: 0}
graph:
  topology: path            # r1-r2-r3-r4: the survivors stay connected
target:
  trajectory:
    x: 5*sin(speed*t - pi/8)
    y: 3 - 0.7*tanh(-0.3*t)
  links:
    r1: 1.0
mission:
  radius: 3.0
  angular_velocity: 2.5
  spacing: even             # 90 degrees, then 120 degrees after the failure
control: {k1: 5, k2: 5, k3: 2, h: {kind: tanh, gain: 0.8}}
estimation: {gain: 5, initial: [0, 0]}
simulation:
  duration: 30
  dt: 0.001
  log_rate: 50
failures:
  - {robot: r4, at: 12.0}   # it stops and drops out of the graph
criteria:                   # the failed robot is not judged after it fails
  after: 24
  radius: 0.05
  angular_velocity: 0.05
  spacing: 0.05
  estimation: 0.01
