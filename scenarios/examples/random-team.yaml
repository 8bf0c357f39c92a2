# yaml-language-server: $schema=../../schemas/scenario.schema.json
name: random-team
description: >
  Twelve robots at random poses (seeded) on a path graph; the first one senses the target.
robots: {count: 12, seed: 7, box: [-10, 10, -10, 10]}
graph:
  topology: path
target:
  trajectory:
    x: 0.5*t
    y: 2*sin(0.1*t)
  links:
    r1: 1.0
mission:
  radius: 5.0
  angular_velocity: 1.5
  spacing: even
control:
  h: {kind: tanh, gain: 0.8}
simulation:
  duration: 60
  dt: 0.002
  log_rate: 25
criteria:
  after: 50
  radius: 0.05
  estimation: 0.01
