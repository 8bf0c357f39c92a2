# yaml-language-server: $schema=../../schemas/scenario.schema.json
name: star-bodies
description: >
  Five robots with bodies (discs of 0.3 m) escort a target on a figure eight, clockwise, on a
  star graph around r1, the one robot that senses the target, with commands clipped to what
  such robots can do. They start outside the circle, bunched on one side but in the star's
  order, so no two cross on the way in; the separation criterion holds them at least 0.5 m
  apart (the free distance between the discs) at every step of the whole run.
  Try --set team.radius=1.3: the discs no longer fit on the circle, and check fails naming the
  pair and the time.
robots:
  - {id: r1, x: 5.00, y: 0.00, theta: -90deg}
  - {id: r2, x: 3.83, y: -3.21, theta: -130deg}
  - {id: r3, x: 0.87, y: -4.92, theta: -170deg}
  - {id: r4, x: -2.50, y: -4.33, theta: -210deg}
  - {id: r5, x: -4.70, y: -1.71, theta: -250deg}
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
actuators:
  v_max: 6                  # m/s
  w_max: 10                 # rad/s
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
