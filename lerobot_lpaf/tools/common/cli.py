"""Argument-parsing helpers shared by the console tools."""

from __future__ import annotations

import argparse
import textwrap
from collections.abc import Mapping


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Appends ``(default: X)`` to an option's help, except when the help already names its default or the
    default says nothing (None, a flag's False/True)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if "default" in text or default is None or isinstance(default, bool) or default == argparse.SUPPRESS:
            return text
        return super()._get_help_string(action)


class ChoicesHelpFormatter(HelpFormatter):
    """:class:`HelpFormatter` whose text (description, epilog) keeps the blocks of :func:`choices_block` as
    written: a paragraph with an indented line is printed as is, other paragraphs are wrapped as argparse wraps
    them."""

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        out = []
        for paragraph in text.split("\n\n"):
            lines = paragraph.splitlines()
            if any(line.startswith(" ") for line in lines):
                out.append("\n".join(indent + line for line in lines))
            else:
                out.append(super()._fill_text(paragraph, width, indent))
        return "\n\n".join(out)


def add_scene_flags(parser: argparse.ArgumentParser, landmark_help: str, no_landmark_help: str) -> None:
    """``--landmark`` / ``--no-landmark`` (``dest="landmark"``, default True): the scene with the landmark behind
    the far wall, or the 4-fold-symmetric table (``--env.landmark``). Each tool says what the scene is used for."""
    scene = parser.add_mutually_exclusive_group()
    scene.add_argument("--landmark", dest="landmark", action="store_true", help=landmark_help)
    scene.add_argument("--no-landmark", dest="landmark", action="store_false", help=no_landmark_help)
    parser.set_defaults(landmark=True)


def choices_block(heading: str, entries: Mapping[str, str], indent: int = 2, width: int = 100) -> str:
    """A block of a tool's ``--help`` (its epilog, printed as written): ``heading``, then one ``name  what it is``
    line per entry of a registry (name -> one-line description), names aligned, descriptions wrapped under
    themselves. An entry without a description shows ``(no description)``, which the tests refuse."""
    names = [f"{' ' * indent}{name}" for name in entries]
    column = max((len(n) for n in names), default=0) + 2
    lines = textwrap.wrap(heading, width=width, break_long_words=False, break_on_hyphens=False)
    for name, about in zip(names, entries.values(), strict=True):
        wrapped = textwrap.wrap(
            " ".join((about or "(no description)").split()),
            width=max(40, width - column),
            break_long_words=False,
            break_on_hyphens=False,
        )
        lines.append(name.ljust(column) + wrapped[0])
        lines += [" " * column + rest for rest in wrapped[1:]]
    return "\n".join(lines)
