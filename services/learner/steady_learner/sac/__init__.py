"""SAC (off-policy): the SB3 model and its observation-SDE policy, the replay buffer, the update schedule,
the training guard and the actor export."""
