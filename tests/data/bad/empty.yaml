# expect:  | empty | 2
