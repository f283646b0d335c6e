# expect: final | the target violates 'v <= 1' \(constraints.0, by 1\) | 2
name: target_violates_path_constraint
states: [x, v]
controls: [u]
dynamics: {x: v, v: u}
bounds: {u: [-1, 1]}
constraints:
  - "v <= 1"
initial: {x: 0, v: 0}
final: {x: 5, v: 2}
solver: {tf0: 5}
