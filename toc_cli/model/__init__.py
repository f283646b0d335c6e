"""The problem and what is derived from it: parsed expressions, the problem, the PMP system, singular-arc laws, the compiled flow, bang-bang structures."""
