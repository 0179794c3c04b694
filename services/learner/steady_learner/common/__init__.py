"""What both algorithm families use: SB3 hyperparameters, SB3's learn() bookkeeping and the running
normalization statistics."""
