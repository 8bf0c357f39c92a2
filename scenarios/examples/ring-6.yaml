# yaml-language-server: $schema=../../schemas/scenario.schema.json
name: ring-6
description: >
  Six robots on a ring graph escort a target on a slow circle; two robots sense the target.
  A ring has one independent cycle, so "twisted" formations are equilibria too (see analyze).
params:
  orbit: 8
robots:
  - {id: r1, x: -6, y: -4, theta: 0}
  - {id: r2, x: -4, y: -7, theta: pi/4}
  - {id: r3, x: 1, y: -8, theta: pi/2}
  - {id: r4, x: 5, y: -6, theta: pi}
  - {id: r5, x: 7, y: -1, theta: -pi/2}
  - {id: r6, x: 3, y: 2, theta: 0}
graph:
  topology: ring            # r1-r2-r3-r4-r5-r6-r1
target:
  trajectory:
    x: orbit*cos(0.1*t)
    y: orbit*sin(0.1*t)
  links:
    r1: 1.0
    r4: 1.0
mission:
  radius: 3.0
  angular_velocity: 2.0
  spacing: even             # 60 degrees apart
control:
  k1: 5
  k2: 5
  k3: 2
  h: {kind: tanh, gain: 0.8}
estimation:
  gain: 5
  initial: [0, 0]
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
