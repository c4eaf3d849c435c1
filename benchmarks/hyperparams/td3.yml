# rl-baselines3-zoo layout: top-level key = env id.  Read by `puma560 train --algo td3`.
Puma560Fault-v0: &puma
  n_timesteps: !!float 1.5e5
  policy: MlpPolicy
  learning_rate: !!float 1e-3
  buffer_size: 300000
  batch_size: 128
  learning_starts: 2000
  gamma: 0.98
  tau: 0.005
  train_freq: 1
  gradient_steps: 1
  policy_delay: 2
  noise_type: normal
  noise_std: 0.1
  policy_kwargs: {net_arch: [64, 64]}
  normalize: false
  eval_freq: 15000
  checkpoint_freq: 15000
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
          action_rate_penalty: 0.5    # discourages bang-bang residuals
    zero_init_actor: true
Puma560-v0: *puma
