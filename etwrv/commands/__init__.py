"""One module per `etwrv` subcommand, each with `add_subparser(subparsers)` (cantools' pattern)."""
