# expect: bounds.x2 | 'x2' is a state, and bounds: limit controls only \(controls: u\); a limit on a state is a path constraint, written constraints: \["-0\.5 <= x2 <= 0\.5"\] | 2
name: bad
states: [x1, x2]
controls: [u]
dynamics:
  x1: x2
  x2: u
bounds:
  u: [-1, 1]
  x2: [-0.5, 0.5]
initial: {x1: -1, x2: 0}
final: {x1: 0, x2: 0}
solver: {tf0: 6}
