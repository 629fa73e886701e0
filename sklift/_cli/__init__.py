"""The subcommands of the ``sklift`` command, one module each (private; see :mod:`sklift.cli`)."""
