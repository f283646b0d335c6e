# expect: bounds.ux | constraints.0 is not a norm bound this version solves | 2
name: thrust3
states: [x, y, z, vx, vy, vz]
controls: [ux, uy, uz]
dynamics: {x: vx, y: vy, z: vz, vx: ux, vy: uy, vz: uz}
bounds: {}
constraints: ["ux**2 + uy**2 + uz**2 <= 1"]
initial: {x: 0, y: 0, z: 0, vx: 0, vy: 0, vz: 0}
final: {x: 1, y: 1, z: 1, vx: 0, vy: 0, vz: 0}
solver: {tf0: 4}
