# rps3 graph processes: how the launcher runs the node processes (rps3.launcher, rps3.scheduling).

# SCHED_FIFO priority of every thread of each node's process, 1-98; 0 = the default time-sharing
# scheduler. Real-time control stacks run their loop this way (ros2_control's control thread): on a
# shared 2-core machine a time-shared controller waits for a slice after its sample arrived and the
# 1 kHz loop misses most deadlines. The order follows the critical chain: the plant (or hardware
# driver) samples and applies commands, the controller closes the loop, the estimator and trajectory
# feed it one sample ahead, the recorder must keep up with everything but is on no deadline, the
# identification solve runs once. The sequencer paces episodes at ~10 Hz: time-sharing is enough.
# Without CAP_SYS_NICE the OS refuses and the nodes run time-shared (each says so in its log and
# on /diagnostics). The kernel keeps 5 % of the CPU for time-shared work (sched_rt_runtime_us).
realtime_priority:
  plant: 0
  controller: 0
  estimator: 0
  trajectory: 0
  recorder: 0
  identification: 0
  sequencer: 0
