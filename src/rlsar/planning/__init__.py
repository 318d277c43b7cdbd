"""The planners (thesis §3.3, §4.3): baselines, greedy, lookahead, the hindsight bound and PPO."""
