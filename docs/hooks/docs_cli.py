"""The CLI reference page, generated from :func:`toolkit.cli.build_parser` at build time.

Nothing here is written by hand: every subcommand, option, default and help string comes from
the argparse parser that ``sacpid`` itself uses, so the page cannot drift from the CLI.
"""

from __future__ import annotations

import argparse
from collections.abc import Iterator

#: Width of the generated usage blocks (independent of the terminal that runs the build).
WIDTH = 96


def subcommands(parser: argparse.ArgumentParser) -> Iterator[tuple[str, argparse.ArgumentParser]]:
    """``(name, parser)`` of every subcommand, in the order ``sacpid --help`` lists them."""
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            yield from action.choices.items()


def _help_of(parser: argparse.ArgumentParser, name: str) -> str:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for choice in action._choices_actions:
                if choice.dest == name:
                    return choice.help or ""
    return ""


def _formatter(parser: argparse.ArgumentParser) -> argparse.HelpFormatter:
    return parser.formatter_class(prog=parser.prog, width=WIDTH)


def _usage(parser: argparse.ArgumentParser) -> str:
    fmt = _formatter(parser)
    fmt.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups)
    return fmt.format_help().strip()


def _cell(text: str) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def _option_rows(parser: argparse.ArgumentParser) -> list[str]:
    rows = []
    fmt = _formatter(parser)
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction | argparse._HelpAction):
            continue
        if action.help == argparse.SUPPRESS:
            continue
        if action.option_strings:
            name = ", ".join(f"`{s}`" for s in action.option_strings)
            if action.nargs != 0:
                metavar = fmt._format_args(action, action.dest.upper())
                name += f" `{metavar}`"
        else:
            name = f"`{action.metavar or action.dest}`"
        if action.required or not action.option_strings:
            default = "required"
        elif action.nargs == 0:
            default = "off" if action.default in (False, None) else f"`{action.default}`"
        elif action.default is None:
            default = "-"
        else:
            default = f"`{action.default}`"
        help_text = fmt._expand_help(action) if action.help else ""
        if action.choices and not isinstance(action, argparse._SubParsersAction):
            help_text += f" (one of: {', '.join(map(str, action.choices))})"
        rows.append(f"| {_cell(name)} | {_cell(default)} | {_cell(help_text)} |")
    return rows


def cli_markdown(parser: argparse.ArgumentParser | None = None) -> str:
    """Markdown of the whole CLI: the top-level usage, then one section per subcommand."""
    if parser is None:
        from toolkit.cli import build_parser

        parser = build_parser()
    lines = [
        f"`{parser.prog}`: {parser.description or ''}",
        "",
        "```text",
        _usage(parser),
        "```",
        "",
        "| command | what it does |",
        "| --- | --- |",
    ]
    subs = list(subcommands(parser))
    for name, _ in subs:
        lines.append(
            f"| [`{parser.prog} {name}`](#{parser.prog}-{name}) | {_cell(_help_of(parser, name))} |"
        )
    for name, sub in subs:
        lines += ["", f"## `{parser.prog} {name}` {{#{parser.prog}-{name}}}", ""]
        text = sub.description or _help_of(parser, name)
        if text:
            lines += [_cell(text), ""]
        lines += ["```text", _usage(sub), "```", ""]
        rows = _option_rows(sub)
        if rows:
            lines += ["| option | default | meaning |", "| --- | --- | --- |", *rows]
    return "\n".join(lines) + "\n"
