# rl-baselines3-zoo layout: top-level key = env id.  Read by `puma560 train --algo ppo`.
Puma560Fault-v0: &puma
  n_timesteps: !!float 1e6
  policy: MlpPolicy
  learning_rate: !!float 3e-4
  n_steps: 2048
  batch_size: 64
  n_epochs: 10
  gamma: 0.98
  gae_lambda: 0.95
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs: {net_arch: [256, 256], log_std_init: -1.0}
  normalize: false
  eval_freq: 100000
  checkpoint_freq: 100000
  env_kwargs: {duration: 20.0}
  env_wrapper:
    - puma560.envs.RandomScenarioWrapper:
        distribution:
          fault_type_probs: {gain: 0.4, bias: 0.2, stuck: 0.1, intermittent: 0.15, paper_phi1: 0.15}
    - puma560.benchmarks.rl.envs.RLControlWrapper:
        hold_steps: 10
        action_scale: [100.0, 300.0, 100.0]
        error_scale: 0.05
        error_clip: 10.0
        action_penalty: 0.0
        action_rate_penalty: 0.5      # discourages bang-bang torques
  residual_overrides:
    env_wrapper:
      - puma560.benchmarks.rl.envs.RLControlWrapper:
          action_scale: [50.0, 300.0, 50.0]
          error_scale: 0.01
          action_penalty: 0.05
    zero_init_actor: true
Puma560-v0: *puma
