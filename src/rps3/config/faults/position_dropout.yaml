description: "The position sensors stop reporting for 300 ms (cable pulled and plugged back)"
duration: "4 s"
faults:
  - {kind: position_dropout, start: 2.0, end: 2.3}
expect:
  # The last measurement is from 1.999 s; the controller's state watchdog sees it older than
  # state_timeout after state_timeout more, and the null command applies in that same period.
  safe_state: true
  safe_within: [watchdog.state_timeout, period]
  # The first measurement after the dropout makes the state fresh again; the estimator (starved
  # too) folds it in after the controller's step of that period, so the controller re-initialises
  # and acts one period later; the reference blends back from where the rods stand.
  resumes: true
  resume_within: [period, period]
