"""The control laws (pure core): Theorem 1 and the rigid baselines, Theorem 2 (elastic joints),
projections, the gain conditions, storage functions, the command's limits and the supervisor
of what a controller may act on. Equation tags refer to ``docs/control-law.md``."""
