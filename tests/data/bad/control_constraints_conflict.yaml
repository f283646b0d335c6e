# expect: constraints.0 | no control within the bounds meets 'a \+ b >= 1.5' \(constraints.0\) and 'a - b >= 1' \(constraints.1\) together | 2
name: control_constraints_conflict
states: [x, y]
controls: [a, b]
dynamics: {x: a, y: b}
bounds: {a: [-1, 1], b: [-1, 1]}
constraints:
  - "a + b >= 1.5"
  - "a - b >= 1"
initial: {x: 0, y: 0}
final: {x: 1, y: 0}
solver: {tf0: 5}
