"""Motion controllers (pure functions with thin stateful wrappers)."""
