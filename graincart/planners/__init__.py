"""Formation planners: flatness maps, formation optimisation and trajectory tracking."""
