name: thrust_norm
title: "Plane double integrator with a thrust-norm bound ux^2 + uy^2 <= 1, rest at (0, 0) to rest at (1, 1)"
states: [x, y, vx, vy]
controls: [ux, uy]
dynamics:
  x: vx
  y: vy
  vx: ux
  vy: uy
bounds: {}
constraints:
  - "ux**2 + uy**2 <= 1"
initial: {x: 0, y: 0, vx: 0, vy: 0}
final:   {x: 1, y: 1, vx: 0, vy: 0}
solver:
  tf0: 4
literature:
  - {method: "Closed form", tf: 2.378414230005442, source: "thrust along the diagonal, then against it: tf = 2 sqrt(D) with D = sqrt(2), 2*2**(1/4)", expect: true}
