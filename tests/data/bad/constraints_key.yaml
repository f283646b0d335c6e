# expect: constraints | path constraints, which this version of toc does not solve yet: the limits it solves with are the controls' bounds: | 2
name: bad
states: [x, v]
controls: [u]
dynamics:
  x: v
  v: u
bounds:
  u: [-1, 1]
constraints:
  - "-0.5 <= v <= 0.5"
initial: {x: -1, v: 0}
final: {x: 0, v: 0}
solver: {tf0: 6}
