# yaml-language-server: $schema=../../schemas/scenario.schema.json
name: star-bodies
description: >
  Five robots with bodies (discs of 0.3 m) escort a target on a figure eight, clockwise, on a
  star graph around r1, the one robot that senses the target. They start outside the circle,
  already in the star's order, so no two cross on the way in; the separation criterion holds
  them at least 0.5 m apart (free distance between the discs) at every step of the run.
  Try --set team.radius=1.3: the discs no longer fit on the circle, and check fails naming the
  pair and the time.
robots:
  - {id: r1, x: 5, y: 0, theta: -pi/2}
  - {id: r2, x: 1.5, y: -4.8, theta: pi}
  - {id: r3, x: -4, y: -3, theta: pi/2}
  - {id: r4, x: -4, y: 3, theta: 0}
  - {id: r5, x: 1.5, y: 4.8, theta: 0}
team:
  radius: 0.3               # m, every robot's body
graph:
  topology: star            # r1 is the hub
target:
  trajectory:
    x: 2*sin(0.2*t)
    y: sin(0.4*t)
  links:
    r1: 1.0
mission:
  radius: 2.0
  angular_velocity: -1.5    # clockwise
  spacing: even
simulation:
  duration: 20
  dt: 0.001
  log_rate: 50
criteria:
  after: 10
  radius: 0.05
  angular_velocity: 0.05
  spacing: 0.05
  separation: 0.5           # m, at every step of the whole run
