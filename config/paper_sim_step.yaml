# The default scenario with a +2 % step of the excitation frequency after convergence
# (docs/physics.md, Appendix A): 7.5 Hz until 29.999 s, 7.65 Hz from 30 s on (a step is
# two knots 1 ms apart; the phase stays continuous). Everything else is
# config/paper_sim.yaml (the paper's scheme converges with steps at 15, 20 and 25 s).
# The run goes on 20 s after the step, so summary.json's rms.tail (RMS(x_p) over the
# last 10 s, 40-50 s) is the level from 10 s after the step on.
# A ROS 2 parameter file: pass it to every node with
#   --ros-args --params-file config/paper_sim_step.yaml
# and to the offline tools (dr-simulate, dr-design, dr-experiment). SI units.
plant_sim:
  ros__parameters:
    primary:            # the real primary structure
      mass: 2.0         # m_p [kg]
      stiffness: 8000.0 # k_p [N/m]
      damping: 4.0      # c_p [N s/m]
      chain:            # extra primary masses (Appendix B); empty = 2DOF
        masses: []
        stiffnesses: []
        dampings: []
    absorber:           # the real absorber
      mass: 0.5               # m_a [kg]
      stiffness: 800.0        # k_a [N/m], coupling to the primary
      damping: 1.5            # c_a [N s/m]
      ground_stiffness: 50.0  # k_g [N/m]
      ground_damping: 0.3     # c_g [N s/m]
    excitation:
      amplitude: 2.0          # [N]
      frequency_hz: 7.5       # real excitation frequency at t = 0 [Hz]
      sweep_rate_hz_per_s: 0.0  # must be 0 beside a frequency profile
      frequency_profile:      # straight lines through (0 s, frequency_hz) and these knots
        times: [29.999, 30.0]        # [s]
        frequencies_hz: [7.5, 7.65]  # [Hz]: +2 % within the 1 ms before 30 s
    actuator:                 # error (b): how the command is realised
      gain_scale: 0.95        # g~ = 0.95 g
      extra_delay: 0.0008     # tau~ = tau + 0.8 ms [s]
      max_force: 0.0          # [N], 0 = no limit
    sensor:
      noise_std: 0.0          # [m]
      resolution: 0.0         # [m], 0 = no quantisation
    sample_rate_hz: 1000.0
    duration: 50.0            # [s]
    seed: 1
    mode: lockstep            # lockstep (deterministic, as fast as it goes) | realtime
    lockstep:
      command_timeout: 10.0   # [s] wall time to wait for a command before failing
      start_timeout: 60.0     # [s] wall time to wait for the other nodes at start
      expected_subscribers: 2 # dr_controller and adaptation_supervisor
      wait_for_nodes: [dr_controller, adaptation_supervisor] # by name, in the plant's namespace
      clock_every: 10         # publish /clock every 10 samples
    exit_when_done: true

dr_controller:
  ros__parameters:
    gain: 0.0                 # [N/m]; the supervisor sets the pair
    delay: 0.0                # [s]
    enabled: true
    max_force: 0.0            # [N], 0 = no limit
    max_delay: 0.5            # [s], the delay buffer
    sample_rate_hz: 1000.0
    watchdog_timeout: 0.5     # [s] of wall time without a sample -> u = 0
    lockstep: true            # compute ahead; wait for the supervisor at its events
    supervisor_timeout: 3.0   # [s] a silent supervisor is given up, the pair kept (< lockstep.command_timeout)
    pair_from_sample: -1      # set by the supervisor with each pair
    max_abs_displacement: 1.0 # [m] larger or NaN samples are rejected

adaptation_supervisor:
  ros__parameters:
    nominal:                  # what the controller is tuned with (hat values)
      absorber_mass: 0.52
      absorber_stiffness: 780.0
      absorber_damping: 1.3
      ground_stiffness: 45.0
      ground_damping: 0.25
      frequency_hz: 7.53      # detected f^ [Hz]; 0 = detect from the data
      primary:                # nominal primary, for the spectrum of (5) / T_c (29)
        mass: 2.0
        stiffness: 8000.0
        damping: 4.0
        chain:
          masses: []
          stiffnesses: []
          dampings: []
    schedule:
      dr_on_time: 5.0               # nominal DR from here [s]
      correction_start_time: 15.0   # first correction [s]
    correction:
      strategy: recursive     # recursive | single_step | off
      cycles_per_window: 3    # N_c
      interval: 5.0           # T_c [s]; 0 = from (29)
      max_steps: 0            # 0 = no limit
    thresholds:
      settle_fraction: 0.02   # eps of T_s = ln(eps)/sigma (29)
      steady_state: 0.05      # (30)
      steady_state_measure: waveform  # (30) on the samples (the paper) | harmonic
      upper: 1.0              # (31) RMS(x_p)/RMS(x_a)
      lower: 0.0              # (32) RMS(x_p) [m]
      converged_step: 0.0     # relative step below which it holds; 0 = never
    safety:                   # the supervisory routine (docs/supervisory-routine.md)
      max_displacement: 0.05  # [m]
      divergence_test: free_response  # free_response | rms_trend (the earlier RMS rule)
      growth_factor: 3.0      # fitted growth of the free part over a span that stops
      growth_windows: 4       # rms_trend only
      growth_periods: 10      # shortest span of the growth fit [nominal periods]
      free_response_floor: 0.05  # judge the free part above this x the reference peak
      max_amplification: 2.5  # a peak heading above this x the reference stops
      model_check: true       # not switched on if the nominal model calls the pair unstable
      model_margin: 0.0       # [1/s] decay the nominal model must predict
      revert_growth: 1.2      # undo a step after which RMS(x_p) > 1.2x its own (0 = never)
    detection:
      window: 2.0             # [s]
    tracking:                 # frequency tracking (docs/tracking.md)
      mode: track               # track: f^ and its rate from x_a, the pair retuned as f^ moves
      window: 4.0             # [s] of x_a per chirp fit (T1)
      update_periods: 1       # periods between estimates (and retunes)
      max_residual: 0.05      # an estimate whose fit leaves more is not taken
      retune_tolerance: 0.0002  # retune when the predicted f^ moved by this fraction
      mass_uncertainty: 0.1   # prior std of M = m_a/s in (T3), relative to m^_a
      delay_uncertainty: 0.002  # [s] prior std of the actuator's extra delay d in (T3)
      band: 0.002             # one measured point of (T3) per band of this relative width
    tuning:
      branch: positive        # positive (the paper's) | negative | auto (better root of (5))
    sample_rate_hz: 1000.0
    controller_node: dr_controller
    service_timeout: 5.0      # [s] for the controller to accept a pair
