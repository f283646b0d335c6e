# expect: final | no control within the bounds meets 'u \+ v >= 1.5' at the target \(constraints.0\) | 2
name: control_constraint_at_target
states: [x, v]
controls: [u]
dynamics: {x: v, v: u}
bounds: {u: [-1, 1]}
constraints:
  - "u + v >= 1.5"
initial: {x: 0, v: 1}
final: {x: 3, v: 0}
solver: {tf0: 5}
