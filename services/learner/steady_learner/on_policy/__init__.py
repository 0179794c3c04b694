"""PPO and A2C (on-policy) in synchronous rounds: rollout fragments, SB3's RolloutBuffer from a round, the
training guard and the actor-critic export."""
