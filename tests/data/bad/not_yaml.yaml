# expect:  | YAML|yaml | 2
name: [unclosed
  states: {x: 
