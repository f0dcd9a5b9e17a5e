description: "The controller dies at 2 s (SIGKILL stand-in: no commands) and restarts at 2.2 s"
duration: "4 s"
faults:
  - {kind: node_kill, start: 2.0, end: 2.2, node: controller}
expect:
  # The last command is from 1.999 s; the plant side's ValveGuard trips when it is older than
  # command_timeout, and outputs null in that period.
  safe_state: true
  safe_within: [watchdog.command_timeout, period]
  # The restarted controller re-initialises (new epoch) in its first period; the ValveGuard
  # resumes on that command.
  resumes: true
  resume_within: [period]
