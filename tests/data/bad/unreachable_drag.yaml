# expect: final | unreachable in any time: the rate of v depends on v and the controls only, and at v = 3.20312 it is at most | 1
name: unreachable_drag
states: [x, v]
controls: [u]
dynamics: {x: v, v: u - 0.1*v*abs(v)}
bounds: {u: [-1, 1]}
initial: {x: 0, v: 0}
final: {x: 100, v: 20}
solver: {tf0: 10}
