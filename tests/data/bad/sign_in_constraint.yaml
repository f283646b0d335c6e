# expect: final_constraints.0 | has sign\(\), which a constraint cannot take | 2
name: sign_in_constraint
states: [x, v]
controls: [u]
dynamics: {x: v, v: u}
bounds: {u: [-1, 1]}
solver: {tf0: 5}
final_constraints: ["sign(v) == 0"]
initial: {x: 1, v: 0}
final: {x: 0}
