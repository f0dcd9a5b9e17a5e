description: "The trajectory node dies at 2 s and restarts at 2.2 s"
duration: "4 s"
faults:
  - {kind: node_kill, start: 2.0, end: 2.2, node: trajectory}
expect:
  safe_state: true
  safe_within: [watchdog.trajectory_timeout, period]
  resumes: true
  resume_within: [period]
