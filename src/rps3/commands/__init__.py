"""Subcommands of the ``rps3`` CLI; each module provides ``register(subparsers)``."""
