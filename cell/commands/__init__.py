"""One module per ``cell`` subcommand; see :mod:`cell.cli` for the naming rule."""
