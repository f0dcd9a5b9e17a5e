description: "Cap-side chamber of cylinder 2 leaks to atmosphere through 2 mm^2 from 2 s on"
duration: "4 s"
faults:
  - {kind: chamber_leak, start: 2.0, cylinder: 1, chamber: a, area: "2 mm^2"}
expect:
  # 2 mm^2 is under 10 % of the valve's 22 mm^2 opening: the valve feeds the leak with a small
  # extra opening, which the pressure loop (K_q + H_2^2/4 eta_2 = 310 1/s) and d_c2 supply within a
  # few ms, so the rods stay well inside the tracking-error limit and the pressures inside the
  # envelope: no safe state is needed and tracking goes on.
  safe_state: false
  resumes: true
