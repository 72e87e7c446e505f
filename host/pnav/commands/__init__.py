"""Subcommands of the `pnav` command.

Every module in this package that defines ``register(subparsers)`` adds one or more subcommands.
A module must keep its top level light (argparse only): heavy imports (Box2D, rerun, canopen)
belong inside the command's handler, so that `pnav --help` stays fast.
"""
