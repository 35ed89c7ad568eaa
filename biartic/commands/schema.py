"""`biartic schema [--name NAME]`: the JSON Schemas of the bus's messages and requests.

For a client written in another language, or a check of a payload: every message and
request as docs/bus.md describes it, generated from the contract's declarations
(contract/schemas.py). Dataflow position: offline.
"""

from __future__ import annotations

import argparse
import json
import sys

from biartic.commands.arguments import Subparsers


def register(subparsers: Subparsers) -> None:
    parser = subparsers.add_parser(
        "schema",
        help="JSON Schemas of every bus message and request",
        description="Print the JSON Schemas of every message and request of the bus as one "
        'document {"messages": ..., "requests": ..., "$defs": ...}, or of one with --name.',
    )
    parser.add_argument("--name", help="one message or request, e.g. Status or CommandRequest")
    parser.set_defaults(run=run)


def run(args: argparse.Namespace) -> int:
    from contract.schemas import named_schema, schema_document, schema_names  # noqa: PLC0415

    if args.name is None:
        document = schema_document()
    elif args.name in schema_names():
        document = named_schema(args.name)
    else:
        known = ", ".join(schema_names())
        print(
            f"biartic schema: error: no message or request {args.name!r} ({known})", file=sys.stderr
        )
        return 2
    print(json.dumps(document, indent=2, sort_keys=True))
    return 0
