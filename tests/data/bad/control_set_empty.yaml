# expect: constraints.0 | no control within the bounds meets 'u >= 2': every control in the box violates it by at least 1 | 2
name: control_set_empty
states: [x, v]
controls: [u]
dynamics: {x: v, v: u}
bounds: {u: [-1, 1]}
constraints:
  - "u >= 2"
initial: {x: 0, v: 0}
final: {x: 1, v: 0}
solver: {tf0: 5}
