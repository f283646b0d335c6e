# expect: final | the target violates 'x\*\*2 \+ v\*\*2 == 0.25' \(final_constraints.0, whatever the free final states\) | 2
name: target_set_empty
states: [x, v]
controls: [u]
dynamics: {x: v, v: u}
bounds: {u: [-1, 1]}
initial: {x: 0, v: 0}
final: {x: 1}
final_constraints:
  - "x**2 + v**2 == 0.25"
solver: {tf0: 5}
