# expect: definitions.a | cycle: a -> b -> c -> a | 2
name: bad
definitions: {a: b + 1, b: c * 2, c: a - x1}
states: [x1, x2]
controls: [u]
dynamics:
  x1: x2
  x2: a + u
bounds:
  u: [-1, 1]
initial: {x1: -1, x2: 1}
final: {x1: 0, x2: 0}
solver: {tf0: 6}
