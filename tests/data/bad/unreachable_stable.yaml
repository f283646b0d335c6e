# expect: final | unreachable in any time: the mode x of the linear dynamics \(eigenvalue -1\) stays in \[-0.01, 0.01\] | 1
name: unreachable_stable
states: [x]
controls: [u]
dynamics: {x: -x + u}
bounds: {u: [-0.01, 0.01]}
initial: {x: 0}
final: {x: 5}
solver: {tf0: 10}
