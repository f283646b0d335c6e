# expect: final_constraints | terminal constraints on expressions, which this version of toc does not solve yet | 2
name: bad
states: [r, v]
controls: [u]
dynamics:
  r: v
  v: u
bounds:
  u: [-1, 1]
initial: {r: 1, v: 0}
final: {r: 2}
final_constraints:
  - "v == 1/sqrt(r)"
solver: {tf0: 6}
