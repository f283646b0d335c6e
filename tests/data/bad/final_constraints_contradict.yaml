# expect: final | no final state meets 'x >= 2' \(final_constraints.0\) and 'x <= 1' \(final_constraints.1\) together | 2
name: final_constraints_contradict
states: [x, v]
controls: [u]
dynamics: {x: v, v: u}
bounds: {u: [-1, 1]}
solver: {tf0: 5}
final_constraints: ["x >= 2", "x <= 1"]
initial: {x: 1, v: 0}
final: {v: 0}
