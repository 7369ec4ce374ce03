# fault_monitor_node parameters (ros2 run ... --ros-args --params-file config/fault_monitor.yaml).
# The same defaults are in auv_fault_recovery/core/fault_detection.py (DetectorConfig); a test
# keeps the two in step. Thrust levels are fractions of each thruster's max (forward) thrust
# (90 N on Girona 500, config/girona500.yaml); a command c gives |c| c of it (0.2 -> 0.04,
# 0.5 -> 0.25), times reverse_thrust / max_thrust for c < 0 (0.78 on the BlueROV2 Heavy's
# T200s). Tuned with bench/bench_fdi.py: 50 Hz samples, 1 N feedback noise and 0.02 command
# noise (the mock vehicle's defaults); at these values a dead thruster at commands >= 0.2 is
# isolated in 0.25 s (p95; target 0.5 s) and 10 min of nominal flight raise no alarm, the
# largest residual of a healthy thruster reaching about half its threshold. doc/benchmarks.md
# has the same figures on the BlueROV2 Heavy (51.5 N forward, 40.2 N reverse), where the same
# 1 N is a larger share of the thrust and the noise floor (noise_sigmas) sets the thresholds.
# Keyed `/**`: applies to the node whatever its namespace and name (`-r __ns:=/auv1`, launch's
# namespace argument); a bare node name would apply only at the root.
/**:
  ros__parameters:
    # On the mock vehicle's clock (its `clock`, /clock at the root; remap /clock to
    # <namespace>/clock under a namespace, as the launch file does). False with a real vehicle
    # whose stamps are wall time: a node warns once when the stamps and its clock disagree.
    use_sim_time: true
    # Vehicle model YAML; empty: the bundled config/girona500.yaml. Read-only.
    vehicle_config: ''
    # Absolute part of the residual threshold. 0.02 = 1.8 N: about 6 standard deviations of the
    # filtered 1 N feedback noise (0.31 N), and half the 0.04 that a dead thruster at command
    # 0.2 leaves (the target's lowest command). PX4's 0.2 (shared/REFERENCE.md) is its
    # throttle guard (FD_ACT_MOT_THR), not a residual threshold: see `guard`. Raised to
    # noise_sigmas filtered-noise standard deviations where that is more (below).
    residual_threshold: 0.02
    # Relative part, fraction of the expected thrust: tolerates a thrust-model mismatch up to
    # ~15 % (the mock vehicle's thrust_scale) and still sees a loss of ~25 % or more at full
    # command. The shape threshold = offset + factor * expected is that of PX4's undercurrent
    # test (FD_ACT_LOW_OFF, FD_ACT_MOT_C2T).
    relative_threshold: 0.2
    # Guarded time the test must fail before a thruster is isolated: PX4's motor-failure
    # timeout, FD_ACT_MOT_TOUT = 100 ms; 5 samples at 50 Hz.
    persistence_s: 0.1
    # Low-pass time constant of the residual: half the 0.2 s rotor lag, so a dead thruster's
    # residual crosses the threshold within ~0.15 s; averages ~10 samples of noise at 50 Hz.
    # 0.15 s costs 0.1 s more latency in the bench for no fewer false alarms.
    filter_time_constant_s: 0.1
    # Evidence only while the expected or the measured thrust is at least 3 % of max (command
    # ~0.17): just under the 0.04 of the target's command 0.2 (PX4's FD_ACT_MOT_THR is 0.2 of
    # throttle), and 8 filtered-noise standard deviations above zero, so that noise alone never
    # opens it. Below it the evidence is held, neither grown nor reset. Raised, like
    # residual_threshold, to noise_sigmas filtered-noise standard deviations where that is more.
    guard: 0.03
    # A fault clears after 1 s of guarded time with the residual below half the threshold
    # (and the healthy model decisively better than the fault's): 5 rotor time constants, long
    # enough that a thruster passing through a good moment does not flicker.
    clear_time_s: 1.0
    clear_fraction: 0.5
    # The prediction may be up to two samples (40 ms at 50 Hz) off in time: a command and its
    # thrust come in one stamped thruster_state sample, but a dropped or out-of-order sample
    # leaves the next command applied over two steps. A residual of delta |de/dt| is then
    # tolerated (without it a surge reversal with one sample off reaches the threshold).
    timing_tolerance_s: 0.04
    # Samples further apart restart the prediction: 25 samples at 50 Hz, more than the link
    # should ever lose. A sample up to this much older than the last is out of order (dropped);
    # older still, the time source restarted. Also how far a stamp may be ahead of the clock.
    max_gap_s: 0.5
    # No evidence for 3 rotor time constants (0.6 s) after a (re)start: the prediction starts
    # from the rotor speed the noisy thrust implies, and its error decays to 5 % by then.
    settle_time_s: 0.6
    # Forgetting time constant of the least-squares fault estimate: 100 samples at 50 Hz, 10
    # rotor time constants; long enough to tell a stuck rotor from a partial one once the
    # command moves, short enough to follow a thruster that changes.
    estimation_window_s: 2.0
    # A published efficiency is re-published when the estimate moves by more than 0.1 (and a
    # partial or inverted efficiency under 0.1 is reported as dead): finer changes would make
    # the recovery node check its plan for nothing. A stuck command: stuck_update_tolerance.
    update_tolerance: 0.1
    # A published stuck command is re-published when its estimate moves by more than 0.005.
    # A stuck rotor's thrust acts all the time, whatever is asked, and the recovery flies
    # against it: 0.31 published for 0.30 is 7 % of that thrust, and it was kept under 0.1. In
    # the scenario matrix's 36 flights with the sway thruster stuck at 0.3 (rest and cruising,
    # three goals, nominal and mismatched water, seeds 0 to 2) with this detector in the loop,
    # the recovery reached 9 of 36 at 0.1 and 0.02, 14 at 0.01, 20 at 0.005, 16 at 0.003
    # (18 December 2026). A refinement does not stop the recovery: the running plan is checked
    # against it (core/recovery/executive.py); at 0.005 it came 1 to 8 times a minute in those flights.
    stuck_update_tolerance: 0.005
    # Standard deviation of each thruster's thrust feedback, N. -1.0 (any negative value): the
    # vehicle file's thrust_feedback_noise_std, else 1 N (the mock vehicle's thrust_noise_std,
    # on which the fractions above were tuned). 0: noise-free feedback, no floor.
    thrust_feedback_noise_std: -1.0
    # Floor of the absolute threshold and of the guard, in standard deviations of the
    # low-passed feedback noise: sigma / max_thrust * sqrt(g / (2 - g)), g the filter gain per
    # sample; 0.0997 under the root at 50 Hz and filter_time_constant_s 0.1, so 1 N of noise is
    # 0.32 N filtered (the detector tracks the factor exactly, any sample rate, from 1 at a
    # restart). The fractions above are absolute: 0.02 is 5.7 such deviations on a 90 N
    # thruster but 3.3 on a T200's 51.5 N, where in bench_fdi's 10 min of nominal flight a
    # healthy thruster's residual reached 0.96 of its threshold. At 4.5 (the floor 0.016 of
    # max thrust on the Girona 500, below both fractions: nothing changes there; 0.028 = 1.42 N
    # on the T200) one filtered sample of healthy noise exceeds the floor with probability
    # 7e-6, and persistence_s asks for 5 in a row. bench_fdi on the BlueROV2 Heavy (seed 1):
    # without the floor the peak residual was 0.96 of the threshold and the latency p95 0.29 s;
    # at 4.0, 0.81 and 0.35 s; at 4.5, 0.72 and 0.44 s; at 5.0, 0.63 and 0.71 s (a dead T200 at
    # reverse command 0.2 leaves 1.61 N, 1.29 N above the relative part: 4.1 filtered
    # deviations). No false alarm at any of them (21 December 2026).
    noise_sigmas: 4.5
    # /diagnostics period, s of the node clock: the 1 Hz of the topic contract. Read-only.
    diagnostics_period_s: 1.0
    # A healthy thruster that gave no evidence (expected and measured thrust below `guard`, or no
    # thruster_state at all) for longer than this is WARN 'not verified' on /diagnostics, not OK.
    # 5 s: 50 times the persistence_s a dead thruster needs to be isolated once commanded, and
    # 5 diagnostics periods, so a thruster briefly idle (a turn, a depth hold) stays OK while
    # one the course does not use (sway on a straight course) is flagged within seconds.
    verification_timeout_s: 5.0
