"""What every ``rcm-bench`` command accepts, before or after its name, and how help looks.

``--log-level``, ``-v/--verbose`` and ``-q/--quiet`` are the program's and every subcommand's
(``rcm-bench run -q`` as well as ``rcm-bench -q run``); given after the subcommand they win.
Help shows each option's default and one example per subcommand.
"""

from __future__ import annotations

import argparse

LOG_LEVELS = ("DEBUG", "INFO", "WARNING", "ERROR")


class DefaultsFormatter(argparse.HelpFormatter):
    """Adds ``(default: X)`` to an option's help unless the help already names its default or
    there is none to name (None, False, an empty list)."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        if text.startswith("example: "):  # a command to copy: never wrapped
            return indent + text
        return super()._fill_text(text, width, indent)

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if (
            "default" in text
            or default in (None, False, [], argparse.SUPPRESS)
            or not action.option_strings
        ):
            return text
        return f"{text} (default: %(default)s)"


def add_common_options(parser: argparse.ArgumentParser, top_level: bool) -> None:
    """The shared options; on a subcommand their defaults are SUPPRESS so that the program's
    own (or its default) stands unless the option is given after the subcommand."""
    default = (lambda value: value) if top_level else (lambda value: argparse.SUPPRESS)
    parser.add_argument(
        "--log-level",
        choices=LOG_LEVELS,
        default=default(None),
        help="library log level (default WARNING; ERROR for campaigns, whose faults are meant "
        "to trip e-stops)",
    )
    parser.add_argument(
        "-v",
        "--verbose",
        action="store_true",
        default=default(False),
        help="log at INFO (what each monitor decides)",
    )
    parser.add_argument(
        "-q",
        "--quiet",
        action="store_true",
        default=default(False),
        help="no progress, errors only",
    )


def common_parent() -> argparse.ArgumentParser:
    parent = argparse.ArgumentParser(add_help=False)
    add_common_options(parent, top_level=False)
    return parent


def subcommand(
    commands: argparse._SubParsersAction, name: str, example: str, **kwargs: object
) -> argparse.ArgumentParser:
    """A subcommand with the shared options, defaults in its help and one example."""
    return commands.add_parser(
        name,
        parents=[common_parent()],
        formatter_class=DefaultsFormatter,
        epilog=f"example: {example}",
        **kwargs,
    )
