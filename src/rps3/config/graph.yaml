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
  identification: -3
  sequencer: 0

# The recorder's middleware threads (Fast DDS's receive threads: each moves an arriving sample
# from the shared-memory port into the reader's history, a few tens of us) run at this value, its
# Python thread at niceness.recorder. Starved, a receive thread lets the port overflow and samples
# are lost. Real-time bench, separate processes, 20 s runs on this VM: with the receive threads at
# -3 the recorder lost samples in 5 of 9 runs; at -10 with a 200-sample reader history in 2 of 3
# (the Python thread fell behind by more than that); at -10 with 2000 (contract.RECORDER_REAL_TIME)
# in 1 of 9 (41 consecutive samples), the loop's own timing unchanged.
recorder_middleware_niceness: -10

# Nodes that share one process: a container (rps3_msgs_py.container, ROS 2 composition), one
# list of node names per container, per platform. Every node not listed runs in a process of its
# own (the default: none shared). Shared, a message between two nodes stays inside the process
# (no shared-memory transport, no wake-up of another process): in lockstep the whole graph in one
# container runs about 3x faster on this VM (docs/benchmarks.md, "Graph timing"). A crash or kill
# then takes the whole container; the container's nice value is its most urgent node's.
# `rps3 launch --layout composed|plant-apart|separate` overrides this with a named layout
# (rps3/config/graph.py LAYOUTS).
containers: []

# A node process that has not built and started spinning its nodes this long after its start (or
# restart) ends the run with an error naming it, instead of a run that waits for it forever. Cold
# start here: 3-10 s (imports, numba kernels); a Fast DDS participant that hangs at creation never.
startup_timeout: 60 s

# A process that is up but whose nodes are not all matched to the publishers of their inputs this
# long after it came up (contract.Status.CONNECTED; each node says on node_status what it lacks) is
# stopped and started again, up to connect_attempts starts in all, then the run ends naming it and
# the topics it had no publisher on. The sequencer starts the run only once every node of its
# platform is connected, so a restart for this never interrupts an episode. Why: the middleware
# occasionally leaves a fresh participant deaf to another one for good (seen in CI: an estimator
# that never received the latched episode, the lockstep loop stalled at the tracking episode).
# Measured here: nodes connected 0.2-6.6 s after they were built, median 1.4 s (116 nodes of graph
# tests, counting matched writers; 0.2-6.8 s counting discovered ones; the slow ones wait for the
# last process of the graph to start).
connect_timeout: 30 s
connect_attempts: 3

# Every node that follows episodes (plant, trajectory, estimator, controller, identification) says
# on node_status which episode it has taken up. One that has not taken up an announced episode
# this long after the announcement is named by the sequencer (LAGGING on its stdout, WARN in its
# log, `not_taken_up_by` on /diagnostics) and restarted by the launcher like a process that does
# not connect (within connect_attempts): connected is not yet heard, and the CI stall above was an
# estimator that never took up an episode. Measured here (graph tests, separate and composed, the
# recorder's receive times of the announcement and of the statuses): 0-0.25 s.
takeup_timeout: 30 s

# Lockstep: a running episode whose sample has not moved this long (the plant's episode_status)
# is named by the sequencer (STALLED, an error in its log, protocol.level ERROR on /diagnostics)
# and the launcher ends the run with every process's last lines, instead of waiting for the run's
# own timeout (400 s in the graph tests: the CI stalls above cost that much each). Far longer than
# a killed node's restart (a cold start is 3-10 s here, startup_timeout above); the
# identification's solve is not an episode and does not count.
stall_timeout: 120 s

# Lockstep, before that: once a running episode has stood at one sample this long, the sequencer
# compares the nodes' /diagnostics (the newest stamp of each 1 kHz stream each node received and
# sent): a reader that, in a report taken after the loop stopped, lacks what its writer's report
# (taken then too: a stopped loop sends nothing new) says it sent has lost its data path after the start (connected at the start is no guarantee
# for the rest of the run). It is named (DEAF) and the launcher restarts it, or its writer when the
# reader is the plant (which holds the platform's state), within connect_attempts. Longer than a
# killed node's cold restart (3-10 s), during which the dead node's stale reports do not count.
deaf_timeout: 20 s
