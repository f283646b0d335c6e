# expect: constraints.0 | not allowed|only plain function calls | 2
name: bad
states: [x, v]
controls: [u]
dynamics:
  x: v
  v: u
bounds:
  u: [-1, 1]
initial: {x: -1, v: 0}
final: {x: 0, v: 0}
solver: {tf0: 6}
constraints: ["__import__(\"os\").system(\"touch /tmp/toc_pwned_bad\") <= 1"]
