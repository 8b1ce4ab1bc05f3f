"""Safe reading of the YAML files that rl_zoo3 writes into a run folder.

rl_zoo3 writes ``<run>/<env>/args.yml`` and ``config.yml`` with ``yaml.dump``, which tags
Python objects: the top-level ``OrderedDict`` as ``!!python/object/apply:collections.OrderedDict``
(a list of ``[key, value]`` pairs) and tuples (e.g. from ``--env-kwargs``) as ``!!python/tuple``.
rl_zoo3 reads them back with ``yaml.UnsafeLoader``, which builds any tagged object, so a run
folder holding ``!!python/object/apply:os.system [...]`` runs that command. :func:`load_run_yaml`
builds plain YAML (``yaml.SafeLoader``) plus those two tags, and refuses any other tag with
:class:`UnsafeYAMLError` before anything is built.
"""

from __future__ import annotations

import os
from collections import OrderedDict
from typing import Any

import yaml

__all__ = ["RunYAMLLoader", "UnsafeYAMLError", "load_run_yaml"]

ORDERED_DICT_TAG = "tag:yaml.org,2002:python/object/apply:collections.OrderedDict"
TUPLE_TAG = "tag:yaml.org,2002:python/tuple"


class UnsafeYAMLError(ValueError):
    """A run-folder YAML file uses a tag that builds Python objects (it could run code).

    :param tag: the refused tag, as written in the file (``!!python/...`` form).
    :param line: its line in the file (1-based).
    :param path: the file, when known.
    """

    def __init__(self, tag: str, line: int, path: str | os.PathLike[str] | None = None) -> None:
        self.tag, self.line, self.path = tag, line, path
        where = f"{os.fspath(path)}, line {line}" if path is not None else f"line {line}"
        super().__init__(
            f"{where}: refused the YAML tag {tag!r}: run-folder files may only use plain YAML, "
            "!!python/tuple and collections.OrderedDict (other tags can run code; see "
            "SECURITY.md)"
        )


def _short_tag(tag: str) -> str:
    """``tag:yaml.org,2002:python/...`` as written in a file: ``!!python/...``."""
    prefix = "tag:yaml.org,2002:"
    return "!!" + tag[len(prefix) :] if tag.startswith(prefix) else tag


class RunYAMLLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` plus what rl_zoo3's ``yaml.dump`` writes: OrderedDicts (as a
    sequence of ``[key, value]`` pairs) and tuples. Any other tag raises
    :class:`UnsafeYAMLError`."""

    def _sequence(self, node: yaml.Node) -> list[Any]:
        """The items of a tagged sequence node (other node kinds are malformed)."""
        if not isinstance(node, yaml.SequenceNode):
            raise yaml.constructor.ConstructorError(
                None, None, f"{_short_tag(node.tag)} must tag a sequence", node.start_mark
            )
        return self.construct_sequence(node, deep=True)

    def construct_ordered_dict(self, node: yaml.Node) -> OrderedDict[Any, Any]:
        """An OrderedDict from what ``yaml.dump`` writes: the argument list of
        ``OrderedDict(pairs)``, i.e. ``[[[key, value], ...]]`` (or ``[]``)."""
        args = self._sequence(node)
        pairs = args[0] if len(args) == 1 else args
        if (
            not isinstance(pairs, list)
            or len(args) > 1
            or not all(isinstance(p, list) and len(p) == 2 for p in pairs)
        ):
            raise yaml.constructor.ConstructorError(
                None, None, "an OrderedDict must be [[[key, value], ...]]", node.start_mark
            )
        return OrderedDict((key, value) for key, value in pairs)

    def construct_tuple(self, node: yaml.Node) -> tuple[Any, ...]:
        """A tuple from a ``!!python/tuple`` sequence."""
        return tuple(self._sequence(node))

    def construct_refused(self, node: yaml.Node) -> None:
        """Every tag without a constructor above: refused, before anything is built."""
        raise UnsafeYAMLError(_short_tag(node.tag), node.start_mark.line + 1)


RunYAMLLoader.add_constructor(ORDERED_DICT_TAG, RunYAMLLoader.construct_ordered_dict)
RunYAMLLoader.add_constructor(TUPLE_TAG, RunYAMLLoader.construct_tuple)
RunYAMLLoader.add_constructor(None, RunYAMLLoader.construct_refused)


def load_run_yaml(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A run's ``args.yml`` or ``config.yml`` as a plain dict (``{}`` for an empty file).

    :raises UnsafeYAMLError: (a ``ValueError``) a tag other than plain YAML, ``!!python/tuple``
        or ``!!python/object/apply:collections.OrderedDict``; the message names the file,
        the line and the tag.
    :raises ValueError: malformed YAML, or a file that does not hold a mapping.
    """
    with open(path, encoding="utf-8") as f:
        try:
            data = yaml.load(f, Loader=RunYAMLLoader)  # noqa: S506  (a SafeLoader subclass)
        except UnsafeYAMLError as exc:
            raise UnsafeYAMLError(exc.tag, exc.line, path) from None
        except yaml.YAMLError as exc:
            message = " ".join(str(exc).split())
            raise ValueError(f"{os.fspath(path)} is not valid YAML: {message}") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ValueError(f"{os.fspath(path)}: expected a mapping, got {type(data).__name__}")
    return dict(data)
