"""Mechanics backends: the bonded discrete element model (:mod:`solvers.mechanics.dem`)."""
