# expect: final.v - 1/sqrt(r) | 'v - 1/sqrt\(r\)' is not a state: final: fixes single states \(r, v\); a condition on an expression at tf is a terminal constraint, written final_constraints: \["v - 1/sqrt\(r\) == 0"\] | 2
name: bad
states: [r, v]
controls: [u]
dynamics:
  r: v
  v: u
bounds:
  u: [-1, 1]
initial: {r: 1, v: 0}
final: {r: 2, "v - 1/sqrt(r)": 0}
solver: {tf0: 6}
