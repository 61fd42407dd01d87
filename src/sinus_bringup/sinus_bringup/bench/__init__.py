"""Benchmarks: FDI and FTC over the scenario catalogue (`benchmark`), speed (`perf`) and
reliability (`reliability`)."""
