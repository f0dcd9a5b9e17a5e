description: "Rod-side pressure transducer of cylinder 1 saturates at full scale for 0.5 s"
duration: "4 s"
faults:
  - {kind: pressure_saturation, start: 2.0, end: 2.5, cylinder: 0, chamber: b}
expect:
  # A reading at full scale is refused as a pressure at once: the first saturated sample is the
  # one at 2.0 s, the null command goes out in the same period.
  safe_state: true
  safe_within: [period]
  resumes: true
  resume_within: [monitor.recovery_time, period]
