"""Exact finishes of a structure: switching times (KKT Newton), varying singular arcs (shooting), the eq. 32 comparison."""
