description: "The spool of valve 2 sticks open (at 5.9 V) at 2 s, while the platform moves"
duration: "14 s"
faults:
  - {kind: stuck_valve, start: 2.0, valve: 1, position: "5.9 V"}
expect:
  # Held open, rod 2 runs off its reference: the tracking-error latch puts every valve at null
  # within reference_lag (fault_suite.reference_lag, as for stuck_valve). No voltage closes the
  # stuck spool, so rod 2 keeps moving at null; once every valve has been at null for
  # shutoff.settle_time with a rod faster than shutoff.motion_at_null, the supply shut-off closes
  # (rps3.safety.SupplyShutoff) and the chambers vent only through its throttle (platform.yaml
  # shutoff): the supply cut, rod 2 drifts on at the throttle's rate (about 15 mm/s) to its end
  # stop, the others creep at about 3 mm/s; at rest once every rod is at most motion_at_null (the
  # creep of healthy valves at null): after the latch and the shut-off's settle time, up to
  # 100 mm of stroke at 15 mm/s.
  safe_state: true
  safe_within: [reference_lag, period]
  resumes: false
  rest_within: [reference_lag, period, shutoff.settle_time, "7 s"]
