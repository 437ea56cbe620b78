# SAC hyper-parameters of the next-best-view agent (rl-baselines3-zoo style: env ID ->
# SB3 keyword arguments). `mem train-nbv` reads this file; CLI flags override single values.
# Paper (Sec. IV-A): batch 256, replay buffer 1e5, learning rate 3e-4, 500k steps on a GPU;
# the default here is what fits ~90 minutes of one CPU process.
MEM-ShelfNBV-v1:
  n_timesteps: 10000
  policy: MultiInputPolicy
  learning_rate: !!float 3e-4
  buffer_size: 100000
  batch_size: 256
  learning_starts: 500
  gamma: 0.95
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  # Entropy coefficient auto-tuned from 0.01 (SB3's "auto" starts at 1.0). Rewards here are
  # ~0.1-1 a step; from 1.0 the entropy bonus outweighed them for thousands of steps (alpha
  # still 0.64 after 1,500 updates), the actor stayed near-uniform and its deterministic
  # action sat at the box centre, repeating one view.
  ent_coef: auto_0.01
  policy_kwargs:
    net_arch: [256, 256]
    share_features_extractor: false
    features_extractor_kwargs:
      features_dim: 128
  env_kwargs:
    budget: 20
    reward: uncertainty
