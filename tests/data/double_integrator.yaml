name: double_integrator
title: Double integrator, rest to rest (tf = 2, one switch at 1)
states: [x, v]
controls: [u]
dynamics:
  x: v
  v: u
bounds:
  u: [-1, 1]
initial: {x: 1, v: 0}
final: {x: 0, v: 0}
solver:
  tf0: 5
