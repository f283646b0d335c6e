name: keep_out
title: "Plane double integrator around a keep-out disk: |ux|, |uy| <= 1, rest (-2, 0) to rest (2, 0), x^2 + y^2 >= 1"
states: [x, y, vx, vy]
controls: [ux, uy]
dynamics:
  x: vx
  y: vy
  vx: ux
  vy: uy
bounds:
  ux: [-1, 1]
  uy: [-1, 1]
constraints:
  - "x**2 + y**2 >= 1"
initial: {x: -2, y: 0, vx: 0, vy: 0}
final:   {x: 2, y: 0, vx: 0, vy: 0}
solver:
  tf0: 6
