# expect: bounds.uy | needs a box \[lower, upper\] in bounds: or a norm bound | 2
name: bad
states: [x, y, vx, vy]
controls: [ux, uy]
dynamics: {x: vx, y: vy, vx: ux, vy: uy}
bounds: {ux: [-1, 1]}
initial: {x: 0, y: 0, vx: 0, vy: 0}
final: {x: 1, y: 1, vx: 0, vy: 0}
solver: {tf0: 4}
