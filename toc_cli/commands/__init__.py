"""The command line: one module per command group (solve/check/table/compare/plot/verify, batch, sweep, init)."""
