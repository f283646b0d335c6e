# expect: dynamics.x2 | u \+ 0.1\*log\(x1 \+ 2\) is not a finite real number on the warm start at tf0 = 5, t = 3.6 | 1
name: nanbvp
states: [x1, x2]
controls: [u]
dynamics: {x1: x2, x2: u + 0.1*log(x1 + 2)}
bounds: {u: [-1, 1]}
initial: {x1: 0, x2: 0}
final: {x1: -3, x2: 0}
linear_model: {A: [[0, 1], [0, 0]], B: [[0], [1]]}
solver: {tf0: 5}
