"""The numpy policies the actors run (SAC's actor, PPO/A2C's actor-critic) and the frozen observation
normalizer shipped with them."""
