# expect: states.1 | name 'lambda' is a reserved word | 2
name: keyword_name
states: [x, lambda]
controls: [u]
dynamics: {x: u, lambda: u}
bounds: {u: [-1, 1]}
initial: {x: 1, lambda: 0}
final: {x: 0, lambda: 0}
solver: {tf0: 5}
