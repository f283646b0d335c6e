# expect:  | mapping | 2
just some text
