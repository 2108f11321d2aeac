"""One module per group of ``chaoswarm`` subcommands: ``add_*`` (arguments) and ``handle_*``."""
