# expect: linear_model | cannot be linearized | 1
name: sing2
states: [x1, x2]
controls: [u]
dynamics: {x1: x2, x2: u + sqrt(x1)}
bounds: {u: [-1, 1]}
initial: {x1: 1, x2: 0}
final: {x1: -1, x2: 0}
solver: {tf0: 5}
