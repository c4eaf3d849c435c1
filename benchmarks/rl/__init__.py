"""RL baselines with stable-baselines3: training wrappers, training command, shipped policies.

* :mod:`benchmarks.rl.envs` -- the RL control period over the 1 kHz plant
  (hold, residual on a classical controller, feature scaling, reward) and the
  fault-randomised training env.
* :mod:`benchmarks.rl.train` -- ``puma560 train`` (hyperparameters from
  ``benchmarks/hyperparams/ALGO.yml``, rl-baselines3-zoo layout).
* :mod:`benchmarks.rl.policy` -- ``load_rl_policy(path, env)``: a shipped policy
  as a 1 kHz ``predict`` like the controllers', the NAME.json schema, safe loading.

Heavy imports (torch, SB3) happen inside functions; importing this package is cheap.
"""
