"""rps3: control stack for pneumatic 3-RPS motion platforms (Tao et al. 2017), core library.

Nothing in this package imports ROS: the mathematics is plain NumPy/SciPy (and numba for the
1 kHz kernels). The ROS 2 nodes live in the rps3_* packages and call into this one.
"""
import os
import sys

__version__ = "0.1.0"

# One numba cache per environment, whoever starts the process (./rps3, ros2 run, pytest), filled
# ahead of any run by ``python -m rps3.kernels`` (scripts/bootstrap): a kernel compiled inside a
# real-time node would take the first tens of seconds of its episode.
os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(sys.prefix, ".numba-cache"))
