# `rps3 simulate`: the demo trajectory (a sine per workspace axis, ramped from rest) and the
# open-loop command. Amplitudes are well inside the strokes (worst rod about 45 mm of 96 mm).
demo:
  amplitude: [0.10, 0.10, 0.03]     # roll rad, pitch rad, heave m
  frequency: [0.5, 0.4, 0.3]        # Hz
  ramp_time: "2 s"                  # smoothstep ramp of the amplitudes from rest
  open_loop_voltage: 5.02           # V, every valve (the nominal null: the platform drifts)
