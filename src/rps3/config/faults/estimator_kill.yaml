description: "The estimator dies at 2 s and restarts (from theta_0) at 3.5 s, dead for longer than watchdog.estimate_timeout"
duration: "5 s"
faults:
  - {kind: node_kill, start: 2.0, end: 3.5, node: estimator}
expect:
  safe_state: true
  safe_within: [watchdog.estimate_timeout, period]
  # The restarted estimator's first estimate comes after the controller's step of that period,
  # so the controller acts again one period later.
  resumes: true
  resume_within: [period, period]
