"""Benchmarks behind ``rps3 bench``: each prints measured figures."""
