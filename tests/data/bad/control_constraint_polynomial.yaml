# expect: constraints.0 | no control within the bounds meets 'u\*\*2 >= 2': every control in the box violates it by at least 1 | 2
name: control_constraint_polynomial
states: [x, v]
controls: [u]
dynamics: {x: v, v: u}
bounds: {u: [-1, 1]}
solver: {tf0: 5}
constraints: ["u**2 >= 2"]
initial: {x: 1, v: 0}
final: {x: 0, v: 0}
