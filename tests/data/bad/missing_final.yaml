# expect: final | required | 2
name: bad
states: [x1, x2]
controls: [u]
dynamics:
  x1: x2
  x2: -x1 + u
bounds:
  u: [-1, 1]
initial: {x1: -1, x2: 1}
solver: {tf0: 6}
