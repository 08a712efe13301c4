"""Subcommands of the ``mobman`` command line.

Every module here defines ``register(subparsers)``; ``shared.cli`` finds them
all, so adding a command means adding a module.
"""
