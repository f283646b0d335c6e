name: dubins_current
title: "Dubins car in a shear current x' = cos(theta) + 0.3 y: its straight segment becomes a singular arc whose control u = -p_x cos(theta)/(p_x cos(theta) + p_y sin(theta)) varies"
states: [x, y, th]
controls: [u]
dynamics:
  x: cos(th) + 0.3*y
  y: sin(th)
  th: u
bounds:
  u: [-1, 1]
initial: {x: 0, y: 0, th: 0}
final:   {x: 5, y: 2, th: 0}
solver:
  tf0: 10
  R: [1]
