# expect: final | 'log\(x\) >= -5' \(final_constraints.0\) is not a finite real number at the target | 2
name: constraint_not_finite_at_target
states: [x, v]
controls: [u]
dynamics: {x: v, v: u}
bounds: {u: [-1, 1]}
solver: {tf0: 5}
final_constraints: ["log(x) >= -5"]
initial: {x: 1, v: 0}
final: {x: -1, v: 0}
