"""One solve: the strategies in order, the rule that chooses the answer, the pipeline, the typed result."""
