"""rl_zoo3's own argument parsers, so that ``reef-train`` and ``reef-enjoy`` take every rl_zoo3
flag with rl_zoo3's meaning.

rl_zoo3 builds each parser inside its command (:func:`rl_zoo3.train.train`,
:func:`rl_zoo3.enjoy.enjoy`) and exposes no function for it, so :func:`parser_of` calls the
command with ``argparse.ArgumentParser.parse_args`` replaced, for the call, by one that hands
back the parser: nothing of the command runs.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable
from typing import Any

from rl_zoo3.utils import StoreDict

__all__ = ["CheckedStoreDict", "parser_of"]


class _ParserTaken(Exception):
    """Raised in place of rl_zoo3's ``parse_args`` once its parser is taken."""


class CheckedStoreDict(StoreDict):
    """rl_zoo3's ``StoreDict`` (``key:value`` pairs, each value ``eval``'d) whose error for a
    value that does not evaluate names the pair (an ``argparse`` error, not a traceback)."""

    def __call__(self, parser: Any, namespace: Any, values: Any, option_string: Any = None) -> None:
        for pair in values:
            try:
                super().__call__(parser, argparse.Namespace(), [pair], option_string)
            except Exception as error:  # eval raises anything
                raise argparse.ArgumentError(
                    self,
                    f"{pair}: the value is not a Python expression ({error}); quote strings, "
                    "e.g. tasks:\"'reef_grid/train'\"",
                ) from None
        super().__call__(parser, namespace, values, option_string)


def parser_of(command: Callable[[], Any]) -> argparse.ArgumentParser:
    """The parser that rl_zoo3's ``command`` builds (every flag, default and action), its
    ``key:value`` flags as :class:`CheckedStoreDict`."""
    taken: list[argparse.ArgumentParser] = []
    parse_args = argparse.ArgumentParser.parse_args

    def take(self: argparse.ArgumentParser, *args: Any, **kwargs: Any) -> Any:
        taken.append(self)
        raise _ParserTaken

    argparse.ArgumentParser.parse_args = take  # type: ignore[method-assign]
    try:
        command()
    except _ParserTaken:
        pass
    finally:
        argparse.ArgumentParser.parse_args = parse_args  # type: ignore[method-assign]
    for action in taken[0]._actions:
        if isinstance(action, StoreDict):
            action.__class__ = CheckedStoreDict
    return taken[0]
