# expect: constraints.0 | no control within the bounds meets 'u \+ v >= 1.5' at the initial state: every control in the box violates it by at least 0.5 | 2
name: control_constraint_at_initial
states: [x, v]
controls: [u]
dynamics: {x: v, v: u}
bounds: {u: [-1, 1]}
constraints:
  - "u + v >= 1.5"
initial: {x: 0, v: 0}
final: {x: 3, v: 0}
solver: {tf0: 5}
