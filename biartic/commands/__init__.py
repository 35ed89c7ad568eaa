"""The subcommands of `biartic`, one module each, and their shared argument types.

Each module has `register(subparsers)`, which adds its parser and sets `run`, the function
`biartic.cli.main` calls with the parsed arguments. Dataflow position: the entry points
around the server's building blocks.
"""
