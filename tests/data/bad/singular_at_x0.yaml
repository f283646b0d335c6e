# expect: dynamics.x2 | u/x1 is not a finite real number at the initial state, t = 0 \(x1 = 0, x2 = 0 | 1
name: sing
states: [x1, x2]
controls: [u]
dynamics: {x1: x2, x2: u / x1}
bounds: {u: [-1, 1]}
initial: {x1: 0, x2: 0}
final: {x1: 1, x2: 0}
solver: {tf0: 5}
