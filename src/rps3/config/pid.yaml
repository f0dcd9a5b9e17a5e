# Joint-space PID baseline (src/rps3/control/pid.py): one loop per cylinder on rod position,
# u = u_m (nominal null, platform.yaml valve.null_voltage) + PID, saturated to 0-10 V.
# Our own tuning on the simulated plant (rps3 simulate --controller pid, 50 kg); not from the paper.
# The position gain is capped by the pneumatic mode: with stiffness ~2.7e4 N/m per leg, ~30 kg per
# leg and viscous friction ~400 N s/m (zeta ~0.2, omega ~30 rad/s) a valve-driven cylinder tolerates
# a loop gain of about 2 zeta omega = 13 1/s; at ~0.4 m/s per volt that is K_p ~ 30 V/m. The
# heavier the load the lower and less damped the mode: without pressure feedback K_p = 20 V/m
# limit-cycled at 2.4 Hz with 75 kg (19 % roll error). The high-passed p_L feedback (standard for
# pneumatic servos) damps it: with it K_p = 30 V/m holds at 20, 50 and 75 kg (12 s compound runs:
# 2.6-3.4 % relative RMS at every load, no rails), while K_p = 45 V/m limit-cycles at 75 kg (a
# gain margin of about 1.5 at the heaviest load). One set of gains for every load: the PID is what
# identification runs under, before the load is known. The velocity feed-forward does the tracking.
joint_pid:
  proportional: 30.0            # V/m
  integral: 20.0                # V/(m s)
  derivative: 2.0               # V s/m, on (desired - filtered measured) rod velocity
  velocity_feedforward: 2.5     # V s/m: ~1/(rod speed per volt beyond the dead zone, ~0.4 m/s/V)
  velocity_cutoff: "30 Hz"      # first-order filter of the differenced position (10 um steps)
  integral_limit: 1.5           # V: largest integral contribution
  dead_zone_compensation: 0.64  # V: the nominal u_dz (valve.dead_zone), added with the output's sign
  compensation_width: 0.03      # V: tanh width of that sign, so sensor noise does not toggle it
  pressure_feedback: 1.0        # V/bar on the high-passed p_L = (p_a - k p_b)/H_p (0.5-1 measured
                                # equally good; 2 costs tracking at 75 kg, 3 limit-cycles)
  position_only_proportional: 20.0   # V/m when the caller gives no pressures (no damping): the
                                # plain loop's cap; 30 V/m without pressure feedback loses the
                                # platform at 75 kg
  pressure_highpass: "3 Hz"     # corner of the high pass: below the 2.4-5 Hz mode, above the
                                # 0.2-1.1 Hz trajectories (0.5 Hz fought the tracking: 8-10 %)
