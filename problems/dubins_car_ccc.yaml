name: dubins_car_ccc
title: "Dubins car (unit speed, unit turning radius) to (1, 0.5, pi): shortest path RLR, bang-bang (no singular arc)"
states: [x, y, theta]
controls: [u]
dynamics:
  x: cos(theta)
  y: sin(theta)
  theta: u
bounds:
  u: [-1, 1]
initial: {x: 0, y: 0, theta: 0}
final:   {x: 1, y: 0.5, theta: pi}
solver:
  tf0: 12
  R: [1]
literature:
  - {method: "Best known (expected)", tf: 6.470961057394618, source: "closed-form Dubins length (Dubins 1957)", note: "tests/analytic.py dubins_length: word RLR, arcs 1.21284847806, 4.80627685549, 0.45183572384", expect: true}
