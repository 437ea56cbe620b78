"""Next-best-view reinforcement learning: the MEM-ShelfNBV-v1 env, SAC feature extractor,
training and the policy's view proposer."""
