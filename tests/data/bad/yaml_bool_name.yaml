# expect: states.1 | YAML read this name as the boolean True | 2
name: yaml_bool_name
states: [x, on]
controls: [u]
dynamics: {x: on, 'on': u}
bounds: {u: [-1, 1]}
initial: {x: 1, 'on': 0}
final: {x: 0, 'on': 0}
solver: {tf0: 5}
