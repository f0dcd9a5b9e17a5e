"""rps3: control stack for pneumatic 3-RPS motion platforms (Tao et al. 2017), core library.

Nothing in this package imports ROS: the mathematics is plain NumPy/SciPy (and numba for the
plant's inner loop). The ROS 2 nodes live in the rps3_* packages and call into this one.
"""
__version__ = "0.1.0"
