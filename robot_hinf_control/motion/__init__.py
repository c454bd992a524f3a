"""What a controller tracks (pure core): the built-in profiles, the piecewise reference and
its planning, and the planner that binds a reference to a law's limits."""
