# rps3 motion cueing (issue 16): vehicle motion -> the platform's roll, pitch, heave.
# Structure of the classical washout after Reid & Nahon 1985 (UTIAS Report 296): gains, high-pass
# washout channels integrated to displacements, tilt coordination of the sustained specific force.
# Their flight-simulator values are the order of magnitude; these are scaled to a +-100 mm
# pneumatic seat (rps3/config/platform.yaml) and a road vehicle. SI units after conversion.
# Vehicle frame: x forward, y left, z up (ISO 8855); the seat faces +x of the platform.

gravity: 9.80665

translational:
  heave:
    # specific-force deviation f_z - g -> heave, integrated twice: order 3 (a 2nd-order section and
    # a 1st-order one) so that a sustained vertical acceleration washes out to neutral (order >= 3
    # is enforced). 0.6 Hz keeps a 1 m/s^2 step at gain 0.4 within ~30 mm.
    gain: 0.4
    order: 3
    cutoff: "0.6 Hz"
    damping: 1.0
    first_order_cutoff: "0.05 Hz"

rotational:
  # vehicle roll / pitch rate -> angle, integrated once: order 2 returns a sustained rate to
  # neutral (order >= 2 enforced). Reid & Nahon's rotational break frequencies are 0.1-0.2 Hz.
  roll:
    gain: 0.7
    order: 2
    cutoff: "0.1 Hz"
    damping: 1.0
    first_order_cutoff: "0.05 Hz"
  pitch:
    gain: 0.7
    order: 2
    cutoff: "0.1 Hz"
    damping: 1.0
    first_order_cutoff: "0.05 Hz"

tilt:
  # sustained surge / sway specific force -> pitch / roll by gravity: pitch = -asin(k f_x / g),
  # roll = asin(k f_y / g), after a 2nd-order low-pass, soft-limited to max_tilt, and rate-limited
  # below the 3 deg/s rotation threshold (Reid & Nahon 1985; Groen & Bles 2004 report 2-3 deg/s).
  longitudinal_gain: 0.8
  lateral_gain: 0.8
  cutoff: "0.4 Hz"
  damping: 1.0
  rate_limit: 0.0436           # 2.5 deg/s: below the ~3 deg/s threshold with a margin
  rate_gain: 2.0               # 1/s: linear range of the tanh rate limiter
  max_tilt: "5.7 deg"          # 0.1 rad: sin(0.1) g = 0.98 m/s^2 of sustained cue

limits:
  # The soft box: each axis passes linearly up to knee x box, then bends smoothly (tanh) onto the
  # box, never beyond. Box + the rate limiter's braking allowance V^2/(2A) (17.5 mrad, 4.5 mm) is
  # checked against the strokes at load (config/cueing.py check_against_platform): about 88 mm of
  # the 96 mm rod limit at the worst corner.
  roll: 0.12
  pitch: 0.12
  heave: "42 mm"
  knee: 0.6
  # Velocity and acceleration bounds of the posture (the rate limiter before the final filter
  # keeps them strictly; the final filter's impulse response is positive, so it keeps them too).
  # The identification excitation (scenarios/compound.yaml) reaches ~0.46 rad/s, 2.1 rad/s^2 in
  # pitch and 0.14 m/s, 0.74 m/s^2 in heave; ARCPI follows the cued sample drive, which uses these
  # bounds up to 98 % (heave acceleration), within 0.25 mrad / 0.2 mm rms (tests/test_cueing.py).
  roll_velocity: 0.35
  pitch_velocity: 0.35
  heave_velocity: 0.15
  roll_acceleration: 3.5       # rad/s^2
  pitch_acceleration: 3.5      # rad/s^2
  heave_acceleration: 2.5
  stroke_margin: "6 mm"        # on top of geometry.stroke_margin (4 mm): 10 mm from the end stops
  max_condition: 40.0          # as control.yaml trajectory.max_condition (cond(J) ~ 6.7 here)
  rod_speed: 0.3               # MPYE-5-1/4 on a 63 mm bore under load: ~0.3-0.5 m/s

smoothing:
  # critically damped 2nd-order rate limiter at 8 Hz (velocity / acceleration bounds above), then a
  # 4th-order critically damped filter at 16 Hz whose states are posture, velocity, acceleration and
  # jerk (C3). Together about 80 ms of delay at low frequency (2/w + 4/w_f); the jerk stays below
  # 0.45 w_f A (positive impulse response), about 160 rad/s^3 and 110 m/s^3.
  limiter_bandwidth: "8 Hz"
  bandwidth: "16 Hz"

input:
  hold_time: "100 ms"          # ten packets of a 100 Hz stream: the last sample is held
  decay_time: "1.5 s"          # then faded (C1 smoothstep) to the neutral input: at rest, level
  resume_time: "0.5 s"         # after a loss, blend from the faded input onto live data
  max_specific_force: 1500.0   # ~150 g: a 50 g crash passes (and is soft-limited), garbage does not
  max_angular_rate: 100.0      # rad/s

occupant:
  # The telemetry is the motion at the occupant's head; the platform's is judged there too
  # (rps3.cueing_quality): a seated adult's head about 0.8 m above the seat's reference point.
  head_height: "0.8 m"
