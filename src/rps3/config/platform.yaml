# rps3 platform configuration: one 3-RPS pneumatic motion seat.
# SI units throughout (Pa, m, kg, s, V, K). A value may be written with a unit ("7 bar"), which
# is converted to SI on load; a unit of the wrong dimension is refused.
# "Table N" / "Eq. N" refer to Tao et al. 2017; docs/equations.md says how the code reads them.

geometry:
  # Not in the paper. Chosen so that the paper's benchmark trajectories (roll 0.28 rad, pitch
  # 0.32 rad, heave 90 mm peak-to-peak, docs/equations.md, Eq. 52) fit inside +-100 mm strokes even
  # when all three axes peak together (compound sine): worst leg below 90 mm.
  base_radius: 0.27            # r_A
  platform_radius: 0.22        # r_B (docs/equations.md, Eq. 2 quotes parasitic motion for 0.3 m)
  mid_stroke_length: 0.50      # L_0: pin-to-pin length of a 63x200 cylinder at half stroke
  leg_angles: ["0 deg", "120 deg", "240 deg"]   # A1, B1 on the x axis (docs/equations.md, Eq. 2)
  stroke_margin: 0.004         # IK refuses poses closer than 4 mm to an end stop
  max_tilt: "25 deg"           # far from the 3-RPS singularities of this geometry

cylinder:
  # ISO 15552, 63 mm bore, 20 mm rod, 200 mm stroke (Table 1: A_a, A_b, L, D, V_0).
  bore_area: 3.12e-3           # A_a = pi 0.0315^2
  annulus_area: 2.803e-3       # A_b = pi (0.0315^2 - 0.010^2); k_area = 0.898
  bore_diameter: 0.063         # D
  stroke: 0.2                  # L
  dead_volume: "0.2 L"         # V_0a = V_0b, includes tubing
  moving_mass: 1.2             # piston + 20 mm x 0.35 m steel rod (about 0.86 kg) + rod eye

air:
  gas_constant: 287.0          # R (Table 1)
  heat_capacity_ratio: 1.4     # gamma_a (Table 1)
  supply_temperature: 295.0    # T_s (Table 1)
  supply_pressure: "7 bar"     # p_s absolute; 6 bar gauge is the usual shop supply
  atmospheric_pressure: "1.013 bar"
  heat_transfer_coefficient: 50.0   # h (Table 1, W/(m^2 K))

orifice:
  # Eq. (5) with the ISO 6358 laminar branch (docs/equations.md, Eq. 5). p_r = 0.528 (critical ratio
  # of air) makes a chamber between two equal orifices settle at 0.806 p_s with a constant C_d
  # (0.786 p_s with Eq. 5's ratio-dependent C_d), close to the paper's p_bal = 0.8077 p_s.
  critical_ratio: 0.528        # p_r
  laminar_ratio: 0.999         # lambda (typically 0.995-0.999; docs/equations.md, Eq. 5)
  discharge_offset: 1.099      # C_d = 1.099 - 0.1075 P_d/P_u (Eq. 5)
  discharge_slope: 0.1075

valve:
  # What the controller is told: FESTO MPYE-5-1/4 datasheet and Table 1.
  null_voltage: 5.02           # u_m (Table 1 prints it as u_c; docs/equations.md, Eqs. 48-49)
  dead_zone: 0.64              # u_dz in volts, compared with |u - u_m| (docs/equations.md)
  max_area: "22 mm^2"          # effective area at full opening (MPYE-5-1/4: about 21-27 mm^2)
  voltage_min: 0.0
  voltage_max: 10.0
  bandwidth: 100.0             # datasheet: about 100 Hz

valve_plant:
  # The simulated valves' truth. Different per valve and from the nominal values on purpose
  # (paper, Sec. 5: "different valves have different dead-zone properties even for the same batch").
  null_voltage: [4.96, 5.07, 5.01]
  dead_zone: [0.70, 0.60, 0.67]
  max_area: ["23.5 mm^2", "24.5 mm^2", "23.0 mm^2"]
  area_exponent: 1.15          # measured MPYE curves are slightly convex (Fig. 4)
  leakage_area: "0.08 mm^2"    # null leakage about 7 l/min (ANR) per path at 7 bar
  natural_frequency: 100.0     # spool, second order
  damping_ratio: 0.7           # continuous limit 2 zeta omega_v = 880 1/s (docs/equations.md)

shutoff:
  # The supply shut-off valve block: closed, no air reaches the valves and their exhaust runs
  # through its throttle. 0.3 mm^2 lets a rod whose spool is stuck open drift at about 15 mm/s to its
  # end stop under the 50 kg seat (the fault suite's stuck_open_valve), well below the stops' 0.1 m/s.
  exhaust_area: "0.3 mm^2"

friction_plant:
  # LuGre; steady state F = (F_c + (F_s - F_c) exp(-(v/v_s)^2)) sign(v) + sigma_2 v.
  # Coulomb about 20 N and viscous 327-412 N s/m from Table 2.
  model: lugre
  coulomb: [20.8, 19.5, 22.3]
  static: [27.0, 25.0, 29.0]
  stribeck_velocity: 0.008
  viscous: [412.0, 327.0, 345.0]
  bristle_stiffness: 2.0e5     # sigma_0: about 0.1 mm pre-sliding displacement at F_c
  bristle_damping: 300.0       # sigma_1
  smoothing_velocity: 1.0e-3   # only for model: stribeck

end_stop:
  stiffness: 2.0e6             # rubber cushion against steel
  damping: 4.0e3

board:
  # Table 2: the empty moving board, about O_B.
  mass: 24.5
  first_moment: [0.3, 3.8, 0.5]           # kg m
  inertia: [1.44, 0.12, 0.09, 0.95, 0.02, 1.65]   # I11 I12 I13 I22 I23 I33, kg m^2

loads:
  # Seat + person on the board (Section 4: 20, 50, 75 kg). COM above the board, slightly off
  # centre as a seated person is; radii of gyration of a seated adult (about 0.2-0.25 m).
  none:
    mass: 0.0
    com_offset: [0.0, 0.0, 0.0]
    radius_of_gyration: [0.0, 0.0, 0.0]
  20kg:
    mass: 20.0
    com_offset: [0.02, 0.0, 0.15]
    radius_of_gyration: [0.15, 0.15, 0.12]
  50kg:
    mass: 50.0
    com_offset: [0.03, 0.01, 0.25]
    radius_of_gyration: [0.20, 0.20, 0.15]
  75kg:
    mass: 75.0
    com_offset: [0.04, -0.01, 0.30]
    radius_of_gyration: [0.22, 0.22, 0.16]

sensors:
  position_resolution: "10 um"   # brief: rod position at about 10 um resolution
  position_noise: "3 um"
  pressure_resolution: "1 mbar"
  pressure_noise: "3 mbar"       # 0-10 bar transducers, a few mbar of noise
  pressure_range: "10 bar"

simulation:
  control_period: "1 ms"
  substeps: 10                   # RK4 at 0.1 ms (docs/equations.md, "Simulation cost")
  gravity: 9.81
  constraint_stabilisation: 200.0   # Baumgarte rate; drift is far below the sensor resolution
  # Plant truth: each valve command acts this long after the measurement it answers (issue 15).
  # On the 0.1 ms substep grid (control_period / substeps); the real-time graph has 0.5-3 ms.
  # 0 = the command acts at once (the in-process runner before issue 15, bit for bit).
  command_delay: "0 ms"

plant_truth:
  # The simulated plant's own copies of constants the controller is also told (cylinder, air,
  # sensors above), as factors on the told values; 1.0 = exactly what the controller is told.
  # Only the plant reads this section (rps3 montecarlo perturbs it, config/montecarlo.yaml).
  cylinder_area_scale: 1.0     # A_a and A_b (bore tolerance, rod seal friction area)
  dead_volume_scale: 1.0       # V_0 (tubing length)
  supply_pressure_scale: 1.0   # p_s (shop supply)
  sensor_noise_scale: 1.0      # rod and pressure noise standard deviations
