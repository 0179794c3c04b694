"""The robot's control loops (SAC and the PPO/A2C worker), their timing, safety, explorers and the installed
weights."""
