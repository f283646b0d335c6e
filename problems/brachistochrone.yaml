name: brachistochrone
title: "Brachistochrone: a bead from rest at (0, 10) to (10, 5) under gravity, y up, speed free at the end; the path angle theta is an interior (angle) control"
states: [x, y, v]
controls: [theta]
constants: {g: 9.80665}
dynamics:
  x: v*sin(theta)
  y: -v*cos(theta)
  v: g*cos(theta)
bounds:
  theta: [-pi, pi]
initial: {x: 0, y: 10, v: 0}
final:   {x: 10, y: 5}
units: {x: m, y: m, v: m/s, theta: rad, t: s}
solver:
  tf0: 3
literature:
  - {method: "Cycloid (closed form)", tf: 1.8016031224530817, source: "tests/analytic.py brachistochrone_time: x = r(phi - sin phi), drop = r(1 - cos phi), T = phi sqrt(r/g)", expect: true}
  - {method: "Dymos (collocation)", tf: 1.8016, source: "Dymos brachistochrone test value"}
