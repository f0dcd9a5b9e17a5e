# rps3 control configuration: every gain of the trajectory check, velocity observer, nominal
# valve map, ARC/ARCPI and SMC. "Table N"/"Eq. N" = Tao et al. 2017; the sections of
# docs/equations.md say how the code reads each equation. Pressures inside the controllers are in
# bar (H_p = 1e5, Eq. 6), so pressure-loop gains are per bar and flows are in bar/s, as in Table 1.

# The load the controllers are told about without identification: only the empty board of
# Table 2 is known to the designer (ARC, SMC). ARCPI replaces it by the identified mass properties.
nominal_load: none

# M_e where it acts as a feedback gain (Eq. 36's M_e K_x e_dot, SMC's M_e lambda e_dot): the empty
# board's, the lightest plant any load gives, so the mechanical loop gain (K_s + M_fb K_x)/m never
# exceeds its empty-board value whatever the true load. "model" = the controller's own (identified)
# model, the paper's exact cancellation: with ARCPI identified at 50 kg carrying 20 kg it
# limit-cycles (valve 3 on its rails 92 % of the time, 720 mbar ripple; measured, arc.py).
feedback_mass: board

trajectory:
  ramp_time: "3 s"          # C3 ramp of every amplitude: x_d and three derivatives start at 0
  stroke_margin: "2 mm"     # on top of geometry.stroke_margin (4 mm): 6 mm from the end stops
  max_condition: 40.0       # cond(J) is about 6.4 at home and < 7.1 at 0.3 rad tilt; 40 is far
                            # from that and far from a singular pose
  check_interval: "10 ms"   # conditioning varies slowly; strokes are checked at every sample

velocity:
  # Steady-state Kalman filter [x, v, a] per rod from the position sensor alone (variance =
  # q^2/12 + sigma^2 from platform.yaml sensors), a a random walk (white jerk). The bandwidth sets
  # the jerk density q = (2 pi f)^6 R dt, the classic tracking-filter rule (velocity.py says why
  # the pressures do not enter).
  bandwidth: "30 Hz"

valve_map:
  # Eq. (48), sign-symmetric: outside the dead zone A = K_A d^2 + K_B d + K_C (d = |u - u_m|/10),
  # from band_area at the dead-zone edge to max_area at the rail; inside it a linear band from 0 to
  # band_area (the rational branch with K_E = K_F = 0, K_G = 1), so the inverse has no 0.64 V jump.
  curvature: 0.15           # measured MPYE curves are mildly convex (Fig. 4); the controller does
                            # not know the plant's exponent
  band_area: "0.4 mm^2"     # about 2 % of the full opening

arc:
  # Table 1 where it gives a value; H_2: docs/equations.md, "Table 1: gains, and why H_2 = 80".
  position_gain: [45.0, 45.0, 45.0]    # K_x (Table 1)
  force_gain: [20.0, 20.0, 20.0]       # K_p (Table 1); with H_1^2/(4 eta_1) = 400 the first step
                                       # acts as 420 N s/m (docs/equations.md, Eqs. 34-39)
  robust_h1: 80.0                      # H_1 (Table 1)
  robust_eta1: 4.0                     # eta_1 (Table 1)
  pressure_gain: [60.0, 60.0, 60.0]    # K_q (Table 1)
  robust_h2: 80.0                      # H_2: Table 1's 200 limit-cycles against a 100 Hz valve
                                       # (docs/equations.md, Table 1).
                                       # K_q + H_2^2/(4 eta_2) = 220 1/s. Measured on the
                                       # 3-RPS plant (compound, 16-40 s): with 100 (310 1/s) the
                                       # poorest model, ARC with the paper's diagonal board M_e at
                                       # 50-75 kg, bursts at high rod speed (0.75-1.5 % rails, up to
                                       # 190 mbar in the worst second); 90 is borderline (20 mbar),
                                       # 80 clean (11 mbar). ARCPI with its identified model holds
                                       # up to 150 (ripple 19 mbar), so 80 leaves it a margin > 2.5.
  robust_eta2: 10.0                    # eta_2 (Table 1)
  es_weight: 1.0                       # Eq. (42)'s -A_a_bar e_s kept as printed
                                       # (docs/equations.md, Eqs. 40-46)
  gamma1: [3000.0, 3000.0, 3000.0]     # d_c1 rate, N per (m/s) per s; not in the paper
  gamma2: [50.0, 50.0, 50.0]           # d_c2 rate, (bar/s) per bar per s; not in the paper
  dc1_max: "150 N"                     # d_c1M, not in the paper
  dc2_max: 5.0                         # d_c2M in bar/s, not in the paper
  dc1_release_time: "0.3 s"            # the force a bumpless start holds (ARC.reset) fades over this
                                       # starts from the stiction that holds the rods, which the
                                       # model cannot explain, and releases it this fast; not in
                                       # the paper
  friction_velocity: "5 mm/s"          # S_f = tanh(v / 5 mm/s)
  initial_theta: [100.0, 20.0, 10.0]   # theta_hat_i(0) without initialisation (Sec. 3.4)
  jerk_feedforward: true               # x_d''' in the computable part of dp_Ld/dt

smc:
  # Baseline: same nominal model (board only), same valve inversion, no adaptation; the unknown
  # load is covered by the switching gains inside boundary layers (no chattering by design).
  surface_slope: [45.0, 45.0, 45.0]    # lambda, same as ARC's K_x
  switching_gain: [800.0, 800.0, 800.0]  # K_1: must exceed the heaviest load's share per leg plus
                                       # its posture-dependent part (75 kg: up to ~450 N); with
                                       # K_1 = 400 N the 75 kg compound run lost the platform
  boundary_layer: "1.0 m/s"            # phi_1: K_1/phi_1 = 800 N s/m inside the layer. A thinner
                                       # layer chatters: K_1/phi_1 = 1000 puts valves on their rails
                                       # (1-2 %, 60-110 mbar ripple > 20 Hz), 4000 gives 70-90 % rail
                                       # share (measured, 50 kg compound)
  pressure_switching_gain: 300.0       # K_2 in bar/s
  pressure_boundary_layer: 1.0         # phi_2 in bar: K_2/phi_2 = 300 1/s, close to ARC's 310
  nominal_theta: [360.0, 20.0, -32.0]  # catalogue viscous and Coulomb friction; rod-side
                                       # atmospheric force -(A_a - A_b) p_atm
                                       # (docs/equations.md, Eqs. 6-7)
  surface_integral: 250.0              # lambda_I (1/s^2) of "SMC-integral" only; "SMC" is the
                                       # classical boundary-layer SMC (lambda_I = 0). The integral
                                       # takes the unmodelled load's offset out of the layer (12 s
                                       # compound: 0.55/0.71/0.11 % at 50 kg, 0.99/1.29/0.13 % at
                                       # 75 kg, no rails); 500 limit-cycles at 75 kg, 1000 at 50 kg,
                                       # so 250 keeps a gain margin of about 2 at the heaviest load
