# yaml-language-server: $schema=../../schemas/scenario.schema.json
name: ring-6
description: >
  Six robots on a ring graph escort a target on a slow circle; two robots sense the target.
  A ring has one independent cycle, so "twisted" formations, in which every edge is off by
  the same 60 degrees and every e_i is still 0, are equilibria too: from other initial poses
  the team can settle into one and miss the spacing criterion.
params:
  orbit: 8
robots:                     # roughly in slot order around the target (r1 east, then clockwise)
  - {id: r1, x: 14.0, y: -0.0, theta: pi/2}
  - {id: r2, x: 10.5, y: -4.3, theta: 0}
  - {id: r3, x: 4.5, y: -6.1, theta: pi}
  - {id: r4, x: 2.5, y: -0.0, theta: -pi/2}
  - {id: r5, x: 4.7, y: 5.6, theta: pi/4}
  - {id: r6, x: 10.5, y: 4.3, theta: -pi/4}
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
