name: two_axis
title: "Two decoupled axes, x'' = u1, y'' = 0.5 u2, rest to rest; the y axis sets tf = 4 and u1 is non-unique"
states: [x, vx, y, vy]
controls: [u1, u2]
dynamics:
  x: vx
  vx: u1
  y: vy
  vy: 0.5*u2
bounds:
  u1: [-1, 1]
  u2: [-1, 1]
initial: {x: 0, vx: 0, y: 0, vy: 0}
final:   {x: 1, vx: 0, y: 2, vy: 0}
solver:
  tf0: 8
  R: [1, 1]
literature:
  - {method: "Best known (expected)", tf: 4.0, source: "closed form: a rest-to-rest bang-bang axis with acceleration a over distance d takes 2*sqrt(d/a); y: 2*sqrt(2/0.5) = 4, x: 2*sqrt(1/1) = 2", expect: true}
