"""Training entry points (each backend in its own module, importing its learner lazily)."""
