"""Studies over the library: Monte Carlo and derivative studies, each ``python -m`` runnable."""
