name: dubins_car
title: "Dubins car (unit speed, unit turning radius) to (5, 2, 0): shortest path LSR, whose straight segment is a singular arc (u = 0)"
states: [x, y, theta]
controls: [u]
dynamics:
  x: cos(theta)
  y: sin(theta)
  theta: u
bounds:
  u: [-1, 1]
initial: {x: 0, y: 0, theta: 0}
final:   {x: 5, y: 2, theta: 0}
solver:
  tf0: 10
  R: [1]
literature:
  - {method: "Best known (expected)", tf: 5.405609387090815, source: "closed-form Dubins length (Dubins 1957)", note: "tests/analytic.py dubins_length: word LSR, arcs 0.41151684607, 4.58257569496, 0.41151684607; the S arc is singular (u = 0), which toc's bang-bang finish cannot represent", expect: true}
