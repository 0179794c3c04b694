"""Exploration strategies (names and parameters) and their noise math: gSDE, Ornstein-Uhlenbeck, low-pass,
parameter noise."""
