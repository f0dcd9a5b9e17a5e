# rps3 safety configuration (issue 5): watchdog timeouts and the limits a measurement must keep.
# All times are simulation time (lockstep) or the node clock. SI after conversion; pressures absolute.

watchdog:
  # 20 periods of the 1 kHz loop: long enough that one late message (the machine stalls 45-195 ms
  # a few times a minute, but lockstep stalls the plant with it) is not a fault, short enough that a
  # valve held open at full flow cannot move a rod more than ~20 mm (about 1 m/s unloaded) before null.
  command_timeout: "20 ms"
  # The controller acts on measurement(k) at step k. A gap in its measurements shorter than the
  # command timeout left the valves on its last command, so it acts at once on the next fresh one,
  # integrating over the gap; longer, the plant holds null and the controller re-initialises.
  # At 10 ms a 12 ms hiccup of the controller's own process re-initialised it while the rods moved
  # (50 ms after a 100 ms stall, on the real-time graph), and ARCPI put two valves on their rails.
  state_timeout: "20 ms"
  # theta changes slowly (its rate is bounded, Eq. 17): a stale estimate is harmless for far longer
  # than a stale measurement. In real time the estimator sends the newest estimate once per batch
  # (10 ms) and lags by as much as the machine makes it: on 2 busy cores 220 ms behind during a
  # rejoin, 125 ms gaps while a restarted estimator caught up. At 200 ms each such lag held the
  # valves at null in fast motion and the rods fell 50 mm; the controller now runs on the newest
  # estimate it holds for up to 1 s (the schema's limit), and a dead estimator still stops it.
  estimate_timeout: "1 s"
  trajectory_timeout: "20 ms"

monitor:
  rod_tolerance: "2 mm"         # beyond the 100 mm half stroke the cushion gives at most ~1 mm
  # Envelope: a chamber of this platform lives between ~0.8 bar (fast expansion against the
  # atmosphere) and the supply (7 bar abs) plus the compression of a fast stop; outside it the
  # reading or the physics is wrong.
  pressure_min: "0.3 bar"
  pressure_max: "8.5 bar"       # below the 10 bar full scale: at full scale a sensor is saturated
  # Holding 75 kg + board needs ~300 N per leg; at valve null the chambers settle near 0.8 p_s, and
  # with p_s = 5 bar the controller still has about half its pressure authority left.
  supply_min: "5 bar"
  # Live sensor: sigma = 3 um noise on a 10 um quantum -> a still rod repeats its reading with
  # probability at most erf(10 / (2 sqrt(2) 3)) = 0.904 per sample (config/safety.py,
  # repeat_probability), so 250 bit-identical readings happen with probability < 0.904^249 = 1.3e-11.
  frozen_window: "250 ms"
  frozen_false_alarm: 1.0e-10
  # ARCPI tracks to well under 1 mm on the rods; a stuck valve or a lost chamber lets a rod fall
  # behind by the trajectory's motion (up to ~80 mm/s), so 10 mm is reached within ~0.2-0.5 s.
  tracking_error_limit: "10 mm"
  recovery_time: "200 ms"

resume:
  # After a hold the rods stand where the valves stopped them while the reference has moved on (up
  # to ~100 mm/s x the outage). The reference starts where the rods are, at their velocity and
  # acceleration (at rest after a hold), and the tracking error it inherits decays onto the
  # trajectory with the C3 ramp of a start from rest (supervisor.RejoinReference), so the
  # re-initialised controller sees no error and no step in position, velocity or acceleration. 1 s
  # keeps the catch-up speed of an offset d below 2.19 d / 1 s (22 mm/s per 10 mm) on top of the
  # trajectory's own.
  rejoin_time: "1 s"
  # The rods' velocity and acceleration at the rejoin, from a quadratic through their tracking
  # error over this window (rps3.velocity.rod_motion): at rest after a hold at null, moving with
  # the plan when a lockstep controller restarts (simulated time stood still). 50 samples give
  # ~0.1 mm/s and ~6 mm/s^2 with the sensor's 4 um.
  motion_window: "50 ms"
  # The reference carries on the rods' motion at the rejoin for about this long, then turns to the
  # trajectory: it runs past the rods by at most 3 T |v_h| + 3 T^2 |a_h| (rods sagging at null at
  # 0.1 m/s and 5 m/s^2: 12 mm at 20 ms), where carried on for the whole blend a sag became a
  # reference that fell on (supervisor.RejoinReference).
  motion_time: "20 ms"

shutoff:
  # Besides an e-stop, the supply shut-off closes when a valve does not close
  # (rps3.safety.SupplyShutoff). Healthy valves at null stop the rods within about 0.3 s (ARC at
  # 6 s of the compound sine: 22 mm/s at 0.2 s, 4 mm/s at 0.3 s), or after a violent stop leave
  # them bouncing on the chambers' air at 40-100 mm/s for another 0.5 s, each way in turn about
  # every 0.1 s (the fault suite's position_freeze), then let them creep at about 1 mm/s (leakage);
  # a spool stuck open keeps its rod going one way.
  settle_time: "0.5 s"
  motion_at_null: "10 mm/s"
  speed_window: "50 ms"         # the sensor's 4 um give 0.1 mm/s of speed noise over it
  drift_time: "0.2 s"
