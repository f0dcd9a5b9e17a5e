description: "Compound sine carrying 75 kg while identification (and the controllers' model) was done with 50 kg: a load the controller was not told about"
duration: "40 s"
load: 75kg
identification_load: 50kg
seed: 0
trajectory:
  roll:  [{amplitude: "0.14 rad", frequency: "0.2 Hz"}]
  pitch: [{amplitude: "0.16 rad", frequency: "0.25 Hz", phase: 0.7}]
  heave: [{amplitude: "45 mm", frequency: "0.3 Hz", phase: 1.4}]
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
