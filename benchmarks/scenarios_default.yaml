# The default scenario distribution of `puma560 sweep` (and of envs.ScenarioSampler).
#
# This file mirrors envs.scenarios.DEFAULT_DISTRIBUTION exactly (a test checks it).
# Copy it and edit any key to make your own distribution: `puma560 sweep --scenarios FILE.yaml`.
# A file may give only the keys it changes; the others keep these defaults.
# Unknown keys, probabilities outside [0, 1], lists of probabilities that do not sum
# to 1 and ranges with low > high are rejected with the key named.
#
# Units: torques N*m, times s (onsets are fractions of the episode), rates 1/s,
# frequencies Hz, masses kg.

# P(0, 1, 2 simultaneous actuator faults); the list may be longer for more faults.
n_faults_probs: [0.1, 0.6, 0.3]

# Fault type of each fault (paper_phi1 is the paper's phi_1 of (71), always on joint 1).
fault_type_probs:
  gain: 0.35          # loss of effectiveness: tau_applied = Gamma * tau
  bias: 0.25          # additive bias torque
  stuck: 0.15         # lock-in-place: the output is frozen at onset
  intermittent: 0.15  # a gain or bias fault in periodic windows
  paper_phi1: 0.10    # the paper's state-dependent fault phi_1 of (71)
  # Sensor faults (on the position reading only; envs.effects.SensorFault) may be added
  # here with a probability: sensor_bias, sensor_drift, sensor_freeze, sensor_dropout
  # (see benchmarks/scenarios_sensor.yaml).  The default draws none.
  # The actuator faults partial_saturation and dead_zone (envs.effects) have probability 0
  # by default too: add e.g. `partial_saturation: 0.1` and `dead_zone: 0.1` (and lower
  # the others so that the probabilities sum to 1) to draw them.

gain_range: [0.1, 0.9]        # remaining effectiveness Gamma, uniform
bias_range: [-30.0, 30.0]     # bias torque, N*m, uniform
onset_range: [0.1, 0.8]       # onset as a fraction of the episode, uniform
abrupt_prob: 0.5              # P(abrupt); else incipient, profile (4) with rate ~ U(rate_range)
rate_range: [0.2, 5.0]        # incipient development rate iota of (4), 1/s
end_prob: 0.2                 # P(the fault recovers) after U(fault_duration_range) s
fault_duration_range: [1.0, 10.0]  # s
period_range: [0.5, 5.0]      # intermittent window period, s
duty_range: [0.2, 0.8]        # intermittent duty fraction

paper_load_prob: 1.0          # P(the paper's load disturbance (69) is on)
sine_prob: 0.5                # P(a sinusoidal torque on a random joint)
sine_amplitude_range: [0.0, 5.0]   # N*m
sine_frequency_range: [0.1, 2.0]   # Hz
random_prob: 0.3              # P(band-limited noise torque on a random joint)
random_std_range: [0.0, 3.0]  # N*m
random_bandwidth_range: [0.5, 5.0] # Hz
payload_prob: 0.3             # P(a payload change at the flange, at a random onset)
payload_mass_range: [0.0, 3.0]     # kg
sensor_bias_range: [-0.05, 0.05]   # sensor_bias value, rad
sensor_drift_range: [-0.01, 0.01]  # sensor_drift slope, rad/s
partial_saturation_fraction_range: [0.1, 0.9]  # partial_saturation: fraction of the range left
dead_zone_width_range: [0.0, 10.0]             # dead_zone: half-width, N*m
