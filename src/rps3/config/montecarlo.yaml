# rps3 montecarlo: robust performance over an envelope of plants (issue 15).
# Each plant's truth is drawn uniformly from these [low, high] ranges, independently per plant,
# from the generator seeded (seed, plant index): plant i is the same whatever the campaign's size.
# Only the plant's truth changes; the controllers are told what platform.yaml tells them (datasheet
# valve, cylinder, air, sensors) and the told load below. Each plant gets its own identification
# (PID excitation carrying the told load); then the occupant sits down, untold.

plants: 100
seed: 0
scenario: compound             # config/scenarios/compound.yaml: the paper's compound sine
told_load: 50kg                # what identification and every controller's model are given
controllers: [PID, SMC, ARC, ARCPI]
duration: "40 s"               # tracking, as the paper's protocol; Eq. (52) over the last 10 s
identification_duration: "30 s"
# A load change mid-run on every plant (0 kg: none): +50 kg, an occupant of 50 kg sits down beside
# the drawn one (same centre of mass); -50 kg, one stands up (the plant starts with the drawn
# occupant + 50 kg). Judged by the time until each axis's |e| is back within 1.5x its largest value
# over the 2 s before the step (target recovery_time). At 25 s of 40 s, Eq. (52)'s window starts
# 5 s after it.
load_step_mass: "0 kg"
load_step_time: "25 s"
recovery_time: "2 s"

envelope:
  valve_null_offset: ["-0.2 V", "0.2 V"]   # per valve, about the datasheet 5.02 V the controller is told
  valve_dead_zone: ["0.5 V", "0.8 V"]      # per valve (told: 0.64 V)
  valve_area_scale: [0.85, 1.15]           # per valve, x the datasheet 22 mm^2
  valve_area_exponent: [1.0, 1.4]          # area curve A = A_max opening^exponent (controller: quadratic fit)
  spool_frequency: ["50 Hz", "150 Hz"]     # spool natural frequency (told bandwidth: 100 Hz)
  friction_scale: [0.5, 2.0]               # per cylinder, x friction_plant (Coulomb, static, viscous)
  supply_pressure: ["6 bar", "7.5 bar"]    # absolute (told: 7 bar)
  dead_volume_scale: [0.7, 1.5]            # x 0.2 L (tubing)
  cylinder_area_scale: [0.97, 1.03]        # bore and annulus areas, x the ISO 15552 values
  sensor_noise_scale: [1.0, 3.0]           # x 3 um rod, 3 mbar pressure noise
  command_delay: ["0 ms", "3 ms"]          # computation + messaging; the real-time graph has 0.5-3 ms
  occupant_mass: ["0 kg", "100 kg"]        # seat + person the controller is not told about
  # the occupant's centre of mass, anywhere in this box (O_B frame: x forward, z up from the board)
  occupant_com_low: [-0.06, -0.06, 0.10]
  occupant_com_high: [0.06, 0.06, 0.35]
  occupant_radius_of_gyration: [0.20, 0.20, 0.15]   # a seated adult (platform.yaml loads)

limit_cycle:                   # a run limit-cycles if either is exceeded on any valve / cylinder
  rail_share: 0.01             # share of the last 10 s with a command on the 0 V or 10 V rail
  ripple: "20 mbar"            # RMS of p_L above 20 Hz (the sensors' noise alone: about 3 mbar)

targets:                       # issue 15, ARCPI across the envelope, fractions of the amplitude A_m
  controller: ARCPI
  e_rms_median: 0.0025
  e_rms_p95: 0.005
  e_rms_worst: 0.008
  e_F_p95: 0.015
