# expect: final.v == 1/sqrt(r) | terminal constraint, written final_constraints: \["v == 1/sqrt\(r\)"\] | 2
name: bad
states: [r, v]
controls: [u]
dynamics:
  r: v
  v: u
bounds:
  u: [-1, 1]
initial: {r: 1, v: 0}
final:
  r: 2
  "v == 1/sqrt(r)": true
solver: {tf0: 6}
