"""The CLI reference page, generated from :func:`toolkit.cli.build_parser` at build time.

Nothing here is written by hand: every subcommand, option, default and help string comes from
the argparse parser that ``sacpid`` itself uses, so the page cannot drift from the CLI.
"""

from __future__ import annotations

import argparse
import re
from collections.abc import Iterator

__all__ = ["cli_markdown", "help_default", "subcommands"]

#: Width of the generated help text (independent of the terminal that runs the build).
WIDTH = 96
#: Width of the usage blocks: what a code block of the theme shows without a scroll bar.
USAGE_WIDTH = 76
#: A default stated in an option's help: ``(default 3)``, ``(default: the plant's)``, ``(3)``.
HELP_DEFAULT = re.compile(r"\(default:?\s+([^()]*?)\)|\((-?[\d.]+(?:e-?\d+)?)\)")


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
    """The full usage, wrapped between its option groups at :data:`USAGE_WIDTH` (never clipped).

    argparse is asked for one unbroken line, which is then split at the spaces outside brackets,
    so a group such as ``[--baseline-seeds B [B ...]]`` stays whole; continuation lines align
    under the first option, or are indented by four when a group would not fit there.
    """
    fmt = parser.formatter_class(prog=parser.prog, width=10**6)
    fmt.add_usage(parser.usage, parser._actions, parser._mutually_exclusive_groups)
    line = " ".join(fmt.format_help().split())
    head = f"usage: {parser.prog}"
    groups = _split_groups(line[len(head) :].strip())
    indent = " " * (len(head) + 1)
    if any(len(indent) + len(g) > USAGE_WIDTH for g in groups):
        indent = " " * 4
    lines, current = [], head
    for group in groups:
        if len(current) + 1 + len(group) > USAGE_WIDTH and current.strip() != head:
            lines.append(current)
            current = indent + group
        else:
            current += " " + group
    return "\n".join([*lines, current])


def _split_groups(text: str) -> list[str]:
    """Split a usage line at the spaces outside ``[]``, ``()`` and ``{}``."""
    groups, depth, start = [], 0, 0
    for i, ch in enumerate(text):
        depth += ch in "[({"
        depth -= ch in "])}"
        if ch == " " and depth == 0:
            if text[start:i]:
                groups.append(text[start:i])
            start = i + 1
    if text[start:]:
        groups.append(text[start:])
    return groups


def help_default(help_text: str) -> str | None:
    """The default an option's help states, when argparse's own default is ``None``.

    Examples
    --------
    >>> help_default("proportional gain (default 3)")
    '3'
    >>> help_default("sample time of the PID (default: the plant's)")
    "the plant's"
    >>> help_default("the step (0.5)")
    '0.5'
    >>> help_default("sample time in s (0: continuous)") is None
    True
    """
    m = HELP_DEFAULT.search(help_text or "")
    if not m:
        return None
    return (m.group(1) if m.group(1) is not None else m.group(2)).strip() or None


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
            stated = help_default(fmt._expand_help(action) if action.help else "")
            if stated is None:
                default = "-"
            else:  # one word is a value (code); a phrase is prose
                default = f"`{stated}`" if " " not in stated else stated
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
