# rps3 graph processes: how the launcher runs the node processes (rps3.launcher, rps3.scheduling).

# Nice value of every thread of each node's process, -20 (first) .. 19 (last); 0 = the default.
# On a shared 2-core machine a time-shared controller waits for a slice after its sample arrived
# and the 1 kHz loop misses deadlines; weights ordered along the critical chain reduce that: the
# plant (or hardware driver) samples and applies commands, the controller closes the loop, the
# estimator and trajectory feed it one sample ahead, the recorder must keep up with everything but
# is on no deadline, the identification solve runs once, the sequencer paces episodes at ~10 Hz.
# A step of 1 is a factor of about 1.25 in CPU share. Negative values need CAP_SYS_NICE; without it
# the nodes run at 0 and say so in their log and on /diagnostics. (SCHED_FIFO was tried and
# rejected: rps3/scheduling.py says why.)
niceness:
  plant: -10
  controller: -10
  estimator: -6
  trajectory: -6
  recorder: -3
  identification: 0
  sequencer: 0
