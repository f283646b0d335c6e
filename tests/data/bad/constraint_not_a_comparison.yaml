# expect: constraints.0 | is not a comparison | 2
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
constraints: ["v + 1"]
