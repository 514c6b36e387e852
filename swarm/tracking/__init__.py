"""Localisation: turning what the tracker sees into each robot's pose and local measurements."""
