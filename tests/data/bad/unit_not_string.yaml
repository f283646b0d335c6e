# expect: units.x2 | must be a unit string such as 'rad/s', got 1 | 2
name: bad
states: [x1, x2]
controls: [u]
units: {x1: m, x2: 1}
dynamics:
  x1: x2
  x2: -x1 + u
bounds:
  u: [-1, 1]
initial: {x1: -1, x2: 1}
final: {x1: 0, x2: 0}
solver: {tf0: 6}
