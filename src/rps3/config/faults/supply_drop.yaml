description: "Supply pressure falls from 7 to 3 bar (abs) for 0.5 s (compressor trips)"
duration: "4 s"
faults:
  - {kind: supply_drop, start: 2.0, end: 2.5, pressure: "3 bar"}
expect:
  # The supply changes during the period that starts at 2.0 s; the measurement at its end shows
  # it (3 bar << supply_min = 5 bar, noise is mbar), the null command goes out then.
  safe_state: true
  safe_within: [period, period]
  # Supply back at 2.5 s: seen one period later, then clear for recovery_time.
  resumes: true
  resume_within: [period, monitor.recovery_time, period]
