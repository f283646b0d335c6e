# expect: final | the target violates 'x \+ v >= 2' \(final_constraints.0, by 1\) | 2
name: target_violates_final_constraint
states: [x, v]
controls: [u]
dynamics: {x: v, v: u}
bounds: {u: [-1, 1]}
initial: {x: 0, v: 0}
final: {x: 1, v: 0}
final_constraints:
  - "x + v >= 2"
solver: {tf0: 5}
