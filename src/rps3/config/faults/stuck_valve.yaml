description: "The spool of valve 3 sticks while the platform starts (0.1 s) and stays stuck"
duration: "4 s"
faults:
  # 0.1 s: the trajectory is still ramping up from rest (ramp_time = 1 s); a spool sticking
  # while idle (contamination) is the common case.
  - {kind: stuck_valve, start: 0.1, valve: 2}
expect:
  # A stuck spool holds its opening, so rod 3 moves at a roughly constant speed (zero if it stuck
  # inside the dead zone) while its reference accelerates along the ramped sines. Whatever that
  # speed, the tracking error (at most tracking_margin before the fault) passes
  # tracking_error_limit once no straight line stays within limit + margin of the reference:
  # reference_lag, computed from the trajectory (fault_suite.reference_lag); the null goes out in
  # that period. The tracking-error fault latches: nothing resumes without an operator's reset.
  # (A spool stuck open cannot be closed by any voltage: the supply shut-off stops that rod once it
  # drifts at null, rps3.safety.SupplyShutoff; stuck_open_valve judges that; the end-stop check
  # still applies here.)
  safe_state: true
  safe_within: [reference_lag, period]
  resumes: false
