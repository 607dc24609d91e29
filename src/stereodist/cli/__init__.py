"""The command line: one thin module per command; the only layer that prints or exits.

Each command module defines ``HELP`` (one line), ``add_arguments(parser)`` and
``run(args) -> int``. Heavy imports happen inside ``run``, after parsing.
"""
