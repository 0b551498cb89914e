"""`optdrive bench ...`: the benchmarks (sim, safety, train). Each prints a table, or one
JSON object with --json."""
