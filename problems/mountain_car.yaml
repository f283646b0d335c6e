name: mountain_car
title: "Mountain car: v' = 0.001 u - 0.0025 cos(3x), |u| <= 1, x >= -1.2, |v| <= 0.07, to x >= 0.5 with v >= 0"
states: [x, v]
controls: [u]
dynamics:
  x: v
  v: 0.001*u - 0.0025*cos(3*x)
bounds:
  u: [-1, 1]
constraints:
  - "x >= -1.2"
  - "-0.07 <= v <= 0.07"
initial: {x: -0.5, v: 0}
final: {}
final_constraints:
  - "x >= 0.5"
  - "v >= 0"
solver:
  tf0: 120
literature:
  - {method: "Independent shooting", tf: 102.36753587857791, source: "tests/analytic.py mountain_car_optimum: the minimum principle with u = +1, -1, +1", expect: true}
  - {method: "Collocation, N = 400", tf: 102.37, source: "Dymos' documentation reports 102.479 for its discretization"}
