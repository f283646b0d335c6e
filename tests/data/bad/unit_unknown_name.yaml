# expect: units.x3 | 'x3' is not a state, a control or t | 2
name: bad
states: [x1, x2]
controls: [u]
units: {x1: m, x3: m}
dynamics:
  x1: x2
  x2: -x1 + u
bounds:
  u: [-1, 1]
initial: {x1: -1, x2: 1}
final: {x1: 0, x2: 0}
solver: {tf0: 6}
