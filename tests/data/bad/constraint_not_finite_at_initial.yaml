# expect: constraints.0 | '1/v <= 5' is not a finite real number at the initial state \(zoo\) | 2
name: constraint_not_finite_at_initial
states: [x, v]
controls: [u]
dynamics: {x: v, v: u}
bounds: {u: [-1, 1]}
solver: {tf0: 5}
constraints: ["1/v <= 5"]
initial: {x: 1, v: 0}
final: {x: 0, v: 0.5}
