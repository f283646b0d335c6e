# expect: name | YAML tag !!python/object/apply:os.system is not allowed | 2
name: !!python/object/apply:os.system ['touch /tmp/toc_pwned_tag']
states: [x1, x2]
controls: [u]
dynamics:
  x1: x2
  x2: -x1 + u
bounds:
  u: [-1, 1]
initial: {x1: -1, x2: 1}
final: {x1: 0, x2: 0}
solver: {tf0: 6}
