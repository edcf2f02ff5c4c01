"""Argument-parsing helpers shared by the console tools."""

from __future__ import annotations

import argparse


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Appends ``(default: X)`` to an option's help, except when the help already names its default or the
    default says nothing (None, a flag's False/True)."""

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        if "default" in text or default is None or isinstance(default, bool) or default == argparse.SUPPRESS:
            return text
        return super()._get_help_string(action)
