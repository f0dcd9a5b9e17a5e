description: "Rod sensor 1 freezes for 0.6 s (reports its last value, bit-identical)"
duration: "4 s"
faults:
  - {kind: position_freeze, start: 2.0, end: 2.6, leg: 0}
expect:
  # Two detections race: bit-identical readings for frozen_window (a live sensor does that with
  # probability < 1e-10, safety.yaml) and the frozen reading falling behind its moving reference
  # by tracking_error_limit. The first frozen reading is the one at 2.0 s, so the later of the two
  # is frozen_window + one period at most.
  safe_state: true
  safe_within: [monitor.frozen_window, period]
  # The tracking-error trip latches (and a sensor that froze needs looking at): the platform holds
  # null until an operator's reset, even after the sensor reports again.
  resumes: false
