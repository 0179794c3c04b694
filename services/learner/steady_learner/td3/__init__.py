"""TD3 (off-policy), with the paper's gSDE: SB3's TD3 with a gSDE policy, the exploration std's own
on-policy objective, and the actor export. Everything else (replay, schedule, guard) is SAC's
(`steady_learner.sac`)."""
