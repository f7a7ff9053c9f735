# The robustness study of the adaptive DR (dr-study): random plants, random nominal
# errors, the supervisor as it is. Run with
#   dr-study config/study_robustness.yaml --out runs/study [--cases N] [--seed S]
# Not a ROS parameter file: it names one (base_scenario) and says how every case
# departs from it. Distributions: {uniform: [lo, hi]} (absolute range),
# {relative: x} (the factor 1 + u, u uniform in [-x, x]), {choice: [...]}, {value: v}.
base_scenario: paper_sim.yaml   # relative to this file
cases: 1000                     # default case count (--cases)
seed: 0                         # default seed (--seed); case i uses default_rng([seed, i])
chunk_size: 500                 # cases per vectorised batch run (memory ~ chunk_size)

plant:                          # the real plant of a case
  primary_mass: {uniform: [1.0, 3.0]}          # m_p [kg]
  primary_frequency_hz: {uniform: [8.0, 16.0]} # sqrt(k_p/m_p)/(2 pi) [Hz]
  primary_damping: {uniform: [1.0, 6.0]}       # c_p [N s/m]
  mass_ratio: {uniform: [0.10, 0.30]}          # m_a / m_p
  absorber_tuning: {relative: 0.30}            # sqrt(k_a/m_a) / (2 pi f): within +-30 %
  absorber_damping: {uniform: [0.5, 2.5]}      # c_a [N s/m]
  ground_stiffness_ratio: {uniform: [0.02, 0.10]}  # k_g / k_a
  ground_damping: {uniform: [0.05, 0.5]}       # c_g [N s/m]
  excitation_amplitude: {uniform: [0.5, 3.0]}  # [N]
  excitation_ratio: {uniform: [0.45, 0.80]}    # f / f_p
  sample_rate_hz: {choice: [1000.0, 2000.0]}   # f_s [Hz]

inaccuracy:                     # nominal = real x (1 + u); the nominal primary is the real one
  absorber_mass: {relative: 0.08}       # m^_a / m_a
  absorber_stiffness: {relative: 0.08}  # k^_a / k_a
  absorber_damping: {relative: 0.30}    # c^_a / c_a
  ground_stiffness: {relative: 0.30}    # k^_g / k_g
  ground_damping: {relative: 0.40}      # c^_g / c_g
  frequency: {relative: 0.008}          # f^ / f
  gain_scale: {relative: 0.10}          # plant_sim.actuator.gain_scale (g~ / g)
  extra_delay: {uniform: [0.0, 0.003]}  # plant_sim.actuator.extra_delay [s] (absolute)

schedule:                       # the schedule rule of every case [s]
  dr_on_time: 5.0               # nominal DR on
  settle_margin: 3.0            # first correction at dr_on_time + T_c + 3 s
  steps: 5                      # correction steps (correction.max_steps), every T_c
  final_windows: 2              # run ends 2 data windows after the check of the last step,
  slack_intervals: 2.0          # plus 2 T_c: room for the waits of (30), which delay every step
  max_interval: 15.0            # cap of T_c
  duration_bin: 10.0            # durations padded up to a multiple (one batch per bin)
  passive_window: 1.0           # passive peak: max |x_p| over the last 1 s before DR on
  # T_c = (29) of the realised nominal pair on the real plant. When that pair is
  # unstable (T_c infinite): desired_pair = T_c of the desired pair on the real plant
  # (max_interval if that is unstable too) | max_interval.
  fallback: desired_pair

criteria:
  stable_abscissa: -0.3         # [1/s] stable: both pairs' sigma below this
  converged_ratio: 0.01         # converged: final RMS(x_p) <= 1 % of the nominal DR's
  late_stop_peak_ratio: 3.0     # a stop of an unstable case with peak ratio above is late
  spectrum_roots: 2             # rightmost roots per spectrum (sigma needs the first)

convergence_map: [inaccuracy.absorber_stiffness, inaccuracy.gain_scale]
sensor_noise_std: 0.0           # [m], every case
# node.dotted.name=value applied to every case, last, e.g.
#   - adaptation_supervisor.safety.divergence_test=rms_trend
overrides: []
