# expect: bounds.u.0 | unknown name | 2
name: bad
states: [x1, x2]
controls: [u]
dynamics:
  x1: x2
  x2: -x1 + u
bounds:
  u: [low, 1]
initial: {x1: -1, x2: 1}
final: {x1: 0, x2: 0}
solver: {tf0: 6}
