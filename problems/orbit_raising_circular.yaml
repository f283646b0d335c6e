name: orbit_raising_circular
title: "Low-thrust orbit raising to any circular orbit of radius at least 1.5237 (terminal constraints; the inequality is active)"
states: [r, u, v]
controls: [phi]
constants: {T: 0.1405, mdot: 0.0749}
definitions:
  m: 1 - mdot*t
dynamics:
  r: u
  u: v**2/r - 1/r**2 + T*sin(phi)/m
  v: -u*v/r + T*cos(phi)/m
bounds:
  phi: [-pi, pi]
initial: {r: 1, u: 0, v: 1}
final:   {u: 0}
final_constraints:
  - "v == 1/sqrt(r)"
  - "r >= 1.5237"
solver:
  tf0: 5
literature:
  - {method: "Independent shooting (to r = 1.5237: the inequality is active)", tf: 3.3155671365849506, source: "tests/analytic.py orbit_raising_optimum", expect: true}
