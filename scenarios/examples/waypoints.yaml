# yaml-language-server: $schema=../../schemas/scenario.schema.json
name: waypoints
description: >
  A target that follows timed waypoints (a C2 cubic spline), escorted by three robots on a
  path graph.
robots:
  - {id: r1, x: -3, y: -3, theta: 0}
  - {id: r2, x: 3, y: -3, theta: pi/2}
  - {id: r3, x: 0, y: 4, theta: pi}
graph:
  topology: path
target:
  waypoints:                # [t (s), x (m), y (m)]
    - [0, 0, 0]
    - [5, 4, 1]
    - [10, 6, 5]
    - [15, 3, 8]
    - [20, 0, 6]
    - [25, -2, 2]
  links:
    r1: 1.0
mission:
  radius: 2.5
  angular_velocity: 2.0
  spacing: even
estimation:
  gain: 5
simulation:
  duration: 25
  dt: 0.001
  log_rate: 50
criteria:
  after: 15
  radius: 0.05
  angular_velocity: 0.05
  spacing: 0.05
  estimation: 0.01
