description: "Heave sine: 90 mm peak-to-peak, roll and pitch held at 0"
duration: "40 s"
load: 50kg
seed: 0
trajectory:
  heave: [{amplitude: "45 mm", frequency: "0.3 Hz"}]
identification:
  enabled: true
  duration: "30 s"
  settle_time: "4 s"
  # Excitation under PID (Sec. 4): two sines per axis at unrelated frequencies, so that
  # velocity (friction), acceleration (mass, first moments) and posture (gravity moments) vary
  # independently; about half of the benchmark amplitudes.
  trajectory:
    roll:  [{amplitude: "0.07 rad", frequency: "0.31 Hz"}, {amplitude: "0.035 rad", frequency: "0.83 Hz", phase: 1.0}]
    pitch: [{amplitude: "0.08 rad", frequency: "0.43 Hz", phase: 0.5}, {amplitude: "0.04 rad", frequency: "0.97 Hz"}]
    heave: [{amplitude: "25 mm", frequency: "0.37 Hz", phase: 2.0}, {amplitude: "12 mm", frequency: "1.13 Hz", phase: 0.3}]
