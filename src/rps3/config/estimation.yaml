# rps3 estimation configuration: online estimator (Sec. 3.1) and parameter identification (Sec. 3.2).
# "Table N" / "Eq. N" / "Sec. N" refer to Tao et al. 2017; docs/equations.md says how the code
# reads them.
# theta_a = [b (N s/m), A_f (N), theta_3 = -F_L + f_n (N)] per axis; theta_b in bar/s (Eq. 6 uses
# p_L in bar, H_p = 1e5).

filter:
  # G_f of Eq. (14), Table 1 "tau_f, omega_f, xi_f = 1, 50, 0.1". With xi = 0.1 it peaks (Q ~ 5) near
  # 8 Hz (docs/equations.md, Eqs. 13-15); kept as printed.
  time_constant: 1.0
  natural_frequency: 50.0
  damping_ratio: 0.1

rls:
  fading_factor: 0.1           # alpha_i (Table 1)
  normalisation: 0.1           # nu_i (Table 1)
  initial_covariance: [100.0, 100.0, 100.0]   # Psi_i(0)_jj = 100 (Table 1)
  covariance_bound: [1000.0, 100.0, 100.0]    # rho_Mi per axis (Sec. 3.4, docs/equations.md)
  rate_bound: [10.0, 10.0, 10.0]              # theta_hat_M = 10 per s (Sec. 3.4;
                                              # docs/equations.md, Eqs. 16-19)
  # S_f(v) = tanh(v / v_eps) (S_f is not specified: docs/equations.md, Eqs. 8-12). 5 mm/s: below the
  # plant's Stribeck velocity (8 mm/s) and above the velocity estimator's noise at 10 um / 1 ms
  # resolution.
  coulomb_velocity: "5 mm/s"
  # theta_b (Eq. 10): the paper gives only theta_Mb = 10 (Sec. 3.4). Same Psi(0) as theta_a (Table 1's
  # value for every diagonal entry) and rho_M equal to it (choice).
  pressure_initial_covariance: 100.0
  pressure_covariance_bound: 100.0
  pressure_rate_bound: 10.0    # theta_hat_Mb = 10 bar/s per s (Sec. 3.4)
  health_time_constant: "1 s"  # running averages in health() (choice)
  adaptation_sign: corrected   # docs/equations.md, Eq. 21; "printed" only shows the divergence

bounds:
  # B_theta is not given in the paper (docs/equations.md, Eqs. 8-12). It must contain Sec. 3.4's
  # initial estimate [100, 20, 10] and every load of the brief, and it is what the ARC robust term
  # (Eq. 39, theta_M = theta_max - theta_min) has to cover, so it is not made wider than needed.
  viscous_min: 20.0            # N s/m; Table 2: 327-412; a lubricated 63 mm seal is never below ~50
  viscous_max: 2000.0          # N s/m; ~5x Table 2 (cold seals)
  coulomb_min: 0.0             # N; A_f >= 0 keeps S_f a dissipative term (Eq. 6)
  coulomb_max: 150.0           # N; ~7x Table 2's 20 N (dry seals after a long stop)
  # theta_3: static share of board + load weight, rod weight and -(A_a - A_b) p_atm ~ -32 N
  # (docs/equations.md, Eqs. 6-7).
  # 24.5 kg board + 300 kg load is about -1100 N per leg; the pneumatic force at 6 bar gauge is
  # A_a (p_s - p_atm) ~ 1870 N, so a static share beyond -1500 N leaves no room to accelerate.
  load_min: -1500.0            # N
  load_max: 300.0              # N; a hanging (pulling) share is bounded by the board's lift-off
  # theta_b = d_n (Eq. 8): unmodelled flow in bar/s. A fully open MPYE-5-1/4 moves p_L of a 0.2 L +
  # half-stroke chamber at roughly 30-60 bar/s; a model error of a third of that is the bound.
  pressure_min: -20.0
  pressure_max: 20.0

load_adaptation:
  # The carried load (seat + occupant) is what a platform in service never tells its controller
  # exactly; its mass and first moment set the posture-dependent gravity moments and the inertia
  # that theta_3's constant cannot follow (docs/equations.md, "Load adaptation"). Adapted as the
  # deviation from the controller's model, with Eqs. 16-21's law on the same filtered data.
  controllers: ARCPI           # none | ARCPI | both (ARC too: it then reaches ARCPI's steady state)
  initial_covariance: [1000.0, 100.0, 100.0, 100.0]   # [m, h_x, h_y, h_z] (choice)
  covariance_bound: [1000.0, 100.0, 100.0, 100.0]
  rate_bound: [50.0, 20.0, 20.0, 20.0]   # kg/s, kg m/s per s: a 50 kg step in about 1 s
  mass_max: "150 kg"                     # seat + heavy adult
  first_moment_min: [-15.0, -15.0, 0.0]  # kg m: 150 kg at 0.1 m either side, never below the board
  first_moment_max: [15.0, 15.0, 60.0]   # ... and at most 0.4 m above it
  inertia_per_mass: [0.125, 0.125, 0.08] # m^2: radii of gyration 0.20/0.20/0.15 m, CoM 0.25 m up

identification:
  # Zero-phase Gaussian smoothing of rod positions AND pressures, with the rod velocity and
  # acceleration taken as the exact derivatives of the smoothed signal (derivative-of-Gaussian
  # kernels): both sides of Eq. (28) then pass through the same filter at every frequency, which a
  # Savitzky-Golay set (different gains for its deriv-0 and deriv-2 fits) does not give. 10 ms
  # keeps 99.8 % of a 1 Hz tone and 82 % of a 5 Hz pneumatic oscillation, on both sides alike;
  # 4 um of position noise becomes ~6e-3 m/s^2, 3 mbar of pressure noise ~1.5 N per equation.
  # Short, because S_f(l_dot) and the products of omega are nonlinear: the longer the kernel, the
  # more a velocity reversal inside it breaks "filter of the product = product of the filters".
  smoothing_sigma: "10 ms"
  sample_stride: 10            # 100 Hz of equations: samples closer than the kernel are not
                               # independent anyway, and the solve stays ~2 s per 25 s of data
  # A row (one leg, one instant) is used only if that leg slid one way at >= 20 mm/s throughout
  # +-3 sigma of the kernel: pre-sliding and Stribeck friction are not in the regressor of Eq. (27)
  # (docs/equations.md, Eqs. 22-33; paper Sec. 4 "smoothing moving status"), and S_f must be
  # saturated over the kernel for the smoothed equation to stay linear. The plant's Stribeck excess
  # exp(-(v/v_s)^2) with v_s = 8 mm/s is 0.2 % of F_s - F_c at 20 mm/s.
  min_rod_speed: "20 mm/s"
  # Real time loses best-effort samples. A run of lost samples up to 5 ms (half the smoothing
  # sigma) is bridged by straight lines: the Gaussian kernel averages over +-30 ms, so the bridge
  # moves a smoothed sample by a fraction of the 3 um / 3 mbar sensor noise. Rows whose kernel
  # support reaches a longer gap are left out; min_rows then decides whether enough is left.
  max_bridged_gap: "5 ms"
  min_rows: 600                # 16 unknowns: at least a few seconds of moving data
  # Column scaling by TYPICAL PARAMETER SIZES (not by the data's column norms, which would make a
  # column of pure sensor noise look well conditioned): a scaled column is the force (N) that a
  # parameter of typical size produces along the data. Typical sizes: board + seated person.
  mass_scale: 50.0             # kg
  first_moment_scale: 5.0      # kg m (Table 2: |mc| ~ 4; 50 kg at 0.1 m)
  inertia_scale: 5.0           # kg m^2 (Table 2: 1-1.7; a seated person adds ~4)
  viscous_scale: 400.0         # N s/m (Table 2)
  coulomb_scale: 20.0          # N (Table 2)
  # Condition number of the scaled observation matrix restricted to the 13 parameters that roll,
  # pitch and heave excite (I13, I23, I33 couple only through the parasitic yaw, second order in
  # the tilt, and are reported with their standard deviation, not required). Measured: a
  # three-axis two-tone compound sine 39 (synthetic) and 40-45 (plant under PID, 20-75 kg); one
  # tone per axis 680; heave with 0.04 rad of tilt 950; heave only 5e5; roll = pitch in lockstep
  # 1e22 (leg 1 hardly slides). 300 keeps a factor of 7 on the good case and refuses the others.
  max_condition_number: 300.0
  min_roll_range: "0.04 rad"   # peak-to-peak: tilts drive the inertia and first-moment columns
  min_pitch_range: "0.04 rad"
  min_heave_range: "10 mm"
  max_sample_jitter: 0.05      # the smoothing kernels assume a uniform grid
