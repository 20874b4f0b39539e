"""GrainCart."""
