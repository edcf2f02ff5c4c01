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


def add_scene_flags(parser: argparse.ArgumentParser, landmark_help: str, no_landmark_help: str) -> None:
    """``--landmark`` / ``--no-landmark`` (``dest="landmark"``, default True): the scene with the landmark behind
    the far wall, or the 4-fold-symmetric table (``--env.landmark``). Each tool says what the scene is used for."""
    scene = parser.add_mutually_exclusive_group()
    scene.add_argument("--landmark", dest="landmark", action="store_true", help=landmark_help)
    scene.add_argument("--no-landmark", dest="landmark", action="store_false", help=no_landmark_help)
    parser.set_defaults(landmark=True)
