"""Hyperparameters as the RL Zoo writes them: one declaration per algorithm, their value parsers, Zoo files,
normalize."""
