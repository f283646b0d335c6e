"""The paper's method: the warm start (eqs 13-16), what prepares the loop, the Fig. 1 loop itself."""
