# expect: dynamics.v | a quote or a prime is not part of an expression | 2
name: prime_in_dynamics
states: [x, v]
controls: [u]
dynamics: {x: v, v: "u - 0.1*x'"}
bounds: {u: [-1, 1]}
initial: {x: 1, v: 0}
final: {x: 0, v: 0}
solver: {tf0: 5}
