"""Offline closed loops (pure core): the batch and stepwise simulation, the offline experiment
(config -> closed loop -> bag -> summary) and parameter sweeps."""
