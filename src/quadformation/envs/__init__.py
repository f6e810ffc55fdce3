"""RL-facing adapters over the batched world: ParallelEnv, vector envs, wrappers."""
