# expect: constraints.0 | the initial state violates 'x >= 0' | 2
name: bad
states: [x, v]
controls: [u]
dynamics:
  x: v
  v: u
bounds:
  u: [-1, 1]
initial: {x: -1, v: 0}
final: {x: 0, v: 0}
solver: {tf0: 6}
constraints: ["x >= 0"]
