description: "The position sensors stop reporting for 300 ms (cable pulled and plugged back)"
duration: "4 s"
faults:
  - {kind: position_dropout, start: 2.0, end: 2.3}
expect:
  # The last measurement is from 1.999 s. Without a measurement the controller has nothing to
  # answer and sends no command, as on the graph; the plant side's ValveGuard trips when the
  # last command is older than command_timeout, and outputs null in that period.
  safe_state: true
  safe_within: [watchdog.command_timeout, period]
  # The first measurement after the dropout comes after a gap longer than state_timeout: the
  # controller holds on it and re-initialises (new epoch) one period later, which the ValveGuard
  # resumes on; the reference blends back from where the rods stand.
  resumes: true
  resume_within: [period, period]
