# What every fault scenario of the in-process suite runs on (rps3.fault_suite).
# ARCPI on the paper's compound benchmark (roll, pitch and heave at once), 50 kg seat load, the
# model identified under PID beforehand as in the paper's protocol (shortened excitation: 12 s).
scenario: compound
load: 50kg
seed: 3
ramp_time: "1 s"                 # amplitudes ramp up over 1 s: faults at 2 s hit a moving platform
identification_duration: "12 s"
identification_settle: "3 s"
# Cushioned end stops of ISO 15552 cylinders absorb a few hundred mm/s at these masses; a rod that
# reaches its stop at 0.1 m/s or less lands softly (a seat occupant feels a bump, nothing breaks).
end_stop_speed: "0.1 m/s"
bad_input_duration: "1.5 s"
