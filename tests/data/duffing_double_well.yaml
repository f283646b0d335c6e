name: duffing_double_well
title: "Double-well Duffing oscillator (x'' = x - x^3 - 0.1 x' + u), u in [-0.06, 0.1], rest in the left well (-1) to rest in the right well (+1) (many switches)"
states: [x, v]
controls: [u]
constants: {d: 0.1}
dynamics:
  x: v
  v: x - x**3 - d*v + u
bounds:
  u: [-0.06, 0.1]
initial: {x: -1, v: 0}
final:   {x: 1, v: 0}
solver:
  tf0: 40
