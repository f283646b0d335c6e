# expect:  | mapping | 2
- name: bad
- states: [x]
