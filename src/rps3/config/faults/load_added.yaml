description: "A 20 kg load is added to the seat at 2 s (someone sits down)"
duration: "4 s"
faults:
  - {kind: load_added, start: 2.0, load: 20kg}
expect:
  # 20 kg is 65 N per leg: the force loop's K_p + H_1^2/4 eta_1 = 420 N s/m with K_x = 45 1/s
  # (about 19 kN/m on the rod) turns it into ~3.5 mm of sag before d_c1 (gamma_1 = 3000) and the
  # estimator's theta_3 take it over within a fraction of a second: under the 10 mm limit.
  safe_state: false
  resumes: true
