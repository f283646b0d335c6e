"""Where candidate answers come from and the one rule that evaluates them: the direct candidate, the multistart, evaluate."""
