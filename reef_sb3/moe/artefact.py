"""The saved mixture's file format: the manifest, its checksums and the allow-list of expert
algorithms, checked before anything is unpickled (see SECURITY.md).

Layout (format version 2; :meth:`reef_sb3.MixtureOfExperts.save` writes it)::

    manifest.json       {"format": "reef_sb3.moe", "format_version": 2, ...,
                         "experts": [{"name", "context", "algo", "file", "num_timesteps",
                                      "sha256"}, ...]}
    manifest.sha256     "<sha256 of manifest.json's bytes>  manifest.json\n"
    experts/000.zip     the first expert, as written by SB3's model.save()
"""

from __future__ import annotations

import hashlib
import importlib
import io
import json
import os
import re
import zipfile
from pathlib import Path
from typing import Any

from stable_baselines3.common.base_class import BaseAlgorithm

from reef_sb3.files import write_atomically

__all__ = [
    "EXPERT_ALGOS",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "MoEFormatError",
    "raise_if_mixture",
    "register_expert_algo",
]

FORMAT_NAME = "reef_sb3.moe"
"""Value of the manifest's ``format`` field."""

FORMAT_VERSION = 2
"""Version of the artefact layout written by :meth:`MixtureOfExperts.save` (1: no
``manifest.sha256``, ``algo`` a dotted class path; 2: ``manifest.sha256``, ``algo`` a name in
:data:`EXPERT_ALGOS`, a ``sha256`` for every expert)."""

MANIFEST = "manifest.json"
"""Name of the manifest inside the artefact."""

MANIFEST_CHECKSUM = "manifest.sha256"
"""Name of the manifest's checksum inside the artefact (``sha256sum`` format)."""

EXPERT_ALGOS: dict[str, str] = {
    "a2c": "stable_baselines3.a2c.a2c.A2C",
    "ddpg": "stable_baselines3.ddpg.ddpg.DDPG",
    "dqn": "stable_baselines3.dqn.dqn.DQN",
    "ppo": "stable_baselines3.ppo.ppo.PPO",
    "sac": "stable_baselines3.sac.sac.SAC",
    "td3": "stable_baselines3.td3.td3.TD3",
    "ars": "sb3_contrib.ars.ars.ARS",
    "crossq": "sb3_contrib.crossq.crossq.CrossQ",
    "qrdqn": "sb3_contrib.qrdqn.qrdqn.QRDQN",
    "tqc": "sb3_contrib.tqc.tqc.TQC",
    "trpo": "sb3_contrib.trpo.trpo.TRPO",
    "ddqn": "reef_sb3.ddqn.ddqn.DDQN",
}
"""The expert algorithms a saved mixture may name (manifest ``algo`` -> class path): SB3's,
sb3-contrib's feed-forward ones and :class:`~reef_sb3.DDQN`. :meth:`MixtureOfExperts.load`
imports only these modules, never one named by the file; :func:`register_expert_algo` adds
others."""


class MoEFormatError(ValueError):
    """A saved mixture is missing, corrupt or inconsistent (the message names the file)."""


# --------------------------------------------------------------------------------------------
# Expert algorithms: the allow-list
# --------------------------------------------------------------------------------------------
_REGISTERED: dict[str, type[BaseAlgorithm]] = {}


def register_expert_algo(algo: type[BaseAlgorithm], name: str | None = None) -> str:
    """Allow a further SB3 algorithm class in saved mixtures (:meth:`MixtureOfExperts.save`
    writes ``name`` into the manifest; :meth:`~MixtureOfExperts.load` maps it back).

    Register the class in every process that saves or loads such a mixture.

    :param algo: an SB3 algorithm class (``BaseAlgorithm`` subclass).
    :param name: its manifest name (default: the class name in lower case).
    :return: the name.
    :raises TypeError: ``algo`` is not an SB3 algorithm class.
    :raises ValueError: the name is taken by another class.
    """
    if not (isinstance(algo, type) and issubclass(algo, BaseAlgorithm)):
        raise TypeError(f"only SB3 algorithm classes can be registered, got {algo!r}")
    name = algo.__name__.lower() if name is None else name
    taken = _REGISTERED.get(name) or EXPERT_ALGOS.get(name)
    if taken is not None and taken not in (algo, _class_path(algo)):
        raise ValueError(f"the expert algorithm name {name!r} is taken by {taken}")
    _REGISTERED[name] = algo
    return name


def _class_path(algo: type) -> str:
    return f"{algo.__module__}.{algo.__qualname__}"


def allowed_names() -> list[str]:
    """The expert algorithm names: :data:`EXPERT_ALGOS` and the registered ones."""
    return sorted({*EXPERT_ALGOS, *_REGISTERED})


def algo_name(algo: type, what: str) -> str:
    """The manifest name of an allowed class (matched by identity, not by name)."""
    for name in allowed_names():
        if _REGISTERED.get(name) is algo or EXPERT_ALGOS.get(name) == _class_path(algo):
            return name
    raise TypeError(
        f"{what} is a {_class_path(algo)}, which is not in the expert allow-list "
        f"{allowed_names()}; register it first with "
        "reef_sb3.moe.register_expert_algo(cls) (in the process that loads it, too)"
    )


def algo_class(algo: str, where: str) -> type[BaseAlgorithm]:
    """The class of a manifest's ``algo``: an allowed name, or (format version 1) the dotted
    class path of an allowed class. Only the allow-list's own modules are ever imported."""
    name = algo if algo in allowed_names() else _name_of_path(algo)
    if name is None:
        raise MoEFormatError(
            f"{where}: unknown algorithm {algo!r}; allowed: {allowed_names()} "
            "(reef_sb3.moe.register_expert_algo adds one)"
        )
    if name in _REGISTERED:
        return _REGISTERED[name]
    module_name, _, attr = EXPERT_ALGOS[name].rpartition(".")
    try:
        return getattr(importlib.import_module(module_name), attr)
    except ImportError as exc:  # sb3-contrib is optional
        raise MoEFormatError(f"{where}: the algorithm {name!r} needs {module_name}: {exc}") from exc


def _name_of_path(class_path: str) -> str | None:
    """The allowed name whose class has this dotted path, if any."""
    for name in allowed_names():
        registered = _REGISTERED.get(name)
        path = _class_path(registered) if registered is not None else EXPERT_ALGOS[name]
        if path == class_path:
            return name
    return None


def raise_if_mixture(path: Any, loader: str) -> None:
    """Refuse to load a mixture artefact as one SB3 model, pointing to
    :meth:`MixtureOfExperts.load` (SB3 would fail with "No data found in the saved file").

    :param path: what was passed to an SB3 ``load``; only paths are checked (``.zip`` may be
        left off), file objects are left to SB3.
    :param loader: the class whose ``load`` was called, for the message.
    :raises MoEFormatError: ``path`` is a mixture artefact.
    """
    if not isinstance(path, str | os.PathLike):
        return
    target = Path(path)
    if not target.is_file():  # SB3 then tries "<path>.zip"
        target = Path(f"{target}.zip")
    try:
        with zipfile.ZipFile(target) as archive:
            names = set(archive.namelist())
    except (OSError, zipfile.BadZipFile):
        return  # SB3 reports it
    if MANIFEST in names and "data" not in names:
        raise MoEFormatError(
            f"{target} is a mixture of experts ({FORMAT_NAME}), not one {loader} model: load "
            f"it with reef_sb3.MixtureOfExperts.load({os.fspath(path)!r})"
        )


# --------------------------------------------------------------------------------------------
# Artefact helpers
# --------------------------------------------------------------------------------------------
def artefact_path(path: str | os.PathLike[str], must_exist: bool = False) -> Path:
    target = Path(path)
    if target.suffix == "":
        target = target.with_suffix(".zip")
    if must_exist and not target.is_file():
        raise FileNotFoundError(f"no saved mixture at {target}")
    return target


def checksum_line(raw: bytes) -> bytes:
    """``manifest.sha256``'s content, in ``sha256sum``'s format."""
    return f"{hashlib.sha256(raw).hexdigest()}  {MANIFEST}\n".encode("ascii")


def write_artefact(target: Path, members: list[tuple[str, bytes]]) -> None:
    """Write a zip of ``members`` (stored: SB3 zips are compressed already) to ``target``
    atomically (:func:`reef_sb3.files.write_atomically`)."""

    def write(tmp: str) -> None:
        with zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED) as archive:
            for member, data in members:
                archive.writestr(member, data)

    write_atomically(target, write)


def open_artefact(target: Path) -> zipfile.ZipFile:
    """The artefact as an open zip; a truncated file raises :class:`MoEFormatError`.

    An artefact stores its experts' zips uncompressed, so a file cut short after one of them
    ends in *that* zip's directory, which ``zipfile`` would open; its members then do not
    start at offset 0, as an artefact's first member (``manifest.json``) does.
    """
    try:
        archive = zipfile.ZipFile(target)
    except (zipfile.BadZipFile, OSError) as exc:
        raise MoEFormatError(
            f"{target} is truncated or not a zip file, so not a saved mixture ({exc})"
        ) from exc
    infos = archive.infolist()
    if infos and min(info.header_offset for info in infos) != 0:
        archive.close()
        raise MoEFormatError(
            f"{target} is truncated, not a valid zip file: it ends inside the artefact (in the "
            "zip of an expert); was a copy or download cut short?"
        )
    return archive


def _read_member(archive: zipfile.ZipFile, member: str, target: Path) -> bytes:
    try:
        return archive.read(member)
    except KeyError:
        raise MoEFormatError(f"{target}: {member!r} is missing from the artefact") from None
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise MoEFormatError(f"{target}: {member!r} is corrupt: {exc}") from exc


def _unverified(target: Path, what: str) -> MoEFormatError:
    return MoEFormatError(
        f"{target}: {what}, so the experts cannot be verified before they are unpickled "
        "(saved by a reef_sb3 without checksums?). If you trust the file, re-save it: "
        "MixtureOfExperts.load(path, allow_unverified=True).save(path)"
    )


def verified_manifest(
    archive: zipfile.ZipFile, target: Path, allow_unverified: bool
) -> dict[str, Any]:
    """``manifest.json``, checked against ``manifest.sha256`` and then parsed."""
    raw = _read_member(archive, MANIFEST, target)
    if MANIFEST_CHECKSUM in archive.namelist():
        line = _read_member(archive, MANIFEST_CHECKSUM, target)
        match = re.fullmatch(rb"([0-9a-f]{64})  manifest\.json\n?", line)
        if match is None:
            raise MoEFormatError(f"{target}: {MANIFEST_CHECKSUM} is not '<sha256>  {MANIFEST}'")
        if hashlib.sha256(raw).hexdigest() != match[1].decode("ascii"):
            raise MoEFormatError(
                f"{target}: {MANIFEST} does not match its sha256 in {MANIFEST_CHECKSUM}: the "
                "artefact is damaged or was edited"
            )
    elif not allow_unverified:
        raise _unverified(target, f"it has no {MANIFEST_CHECKSUM}")
    manifest = _parse_manifest(raw, target)
    missing = [entry["name"] for entry in manifest["experts"] if "sha256" not in entry]
    if missing and not allow_unverified:
        raise _unverified(target, f"the manifest gives no sha256 for the experts {missing}")
    return manifest


def verified_expert(
    archive: zipfile.ZipFile, entry: dict[str, Any], target: Path, where: str
) -> bytes:
    """An expert file's bytes, checked against its manifest ``sha256`` (an entry without one
    passed :func:`verified_manifest` only under ``allow_unverified``)."""
    data = _read_member(archive, entry["file"], target)
    sha = entry.get("sha256")
    if sha is not None and hashlib.sha256(data).hexdigest() != sha:
        raise MoEFormatError(f"{where} is corrupt: its sha256 does not match the manifest")
    return data


def load_expert(
    algo: type[BaseAlgorithm],
    data: bytes,
    where: str,
    device: str,
    custom_objects: dict[str, Any] | None,
) -> BaseAlgorithm:
    """One verified expert zip, loaded by its SB3 class."""
    try:
        return algo.load(io.BytesIO(data), device=device, custom_objects=custom_objects)
    except Exception as exc:  # SB3 raises many kinds on a broken zip
        raise MoEFormatError(f"{where} could not be loaded by {algo.__name__}: {exc}") from exc


def _parse_manifest(raw: bytes, target: Path) -> dict[str, Any]:
    """Decode and validate ``manifest.json``; every problem raises :class:`MoEFormatError`."""
    where = f"{target}: {MANIFEST}"
    try:
        manifest = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise MoEFormatError(f"{where} is not valid JSON: {exc}") from exc
    if not isinstance(manifest, dict):
        raise MoEFormatError(f"{where} must hold a JSON object, got {type(manifest).__name__}")
    if manifest.get("format") != FORMAT_NAME:
        raise MoEFormatError(f"{where}: format is {manifest.get('format')!r}, not {FORMAT_NAME!r}")
    version = manifest.get("format_version")
    if not isinstance(version, int) or not 1 <= version <= FORMAT_VERSION:
        raise MoEFormatError(
            f"{where}: format_version {version!r} is not supported (this reef_sb3 reads "
            f"1..{FORMAT_VERSION}; upgrade reef_sb3 for newer files)"
        )
    for key, kind in (("dispatch", str), ("context_dim", int), ("experts", list)):
        if not isinstance(manifest.get(key), kind):
            raise MoEFormatError(f"{where}: field {key!r} missing or not a {kind.__name__}")
    if not isinstance(manifest.get("trainer_kwargs", {}), dict):
        raise MoEFormatError(f"{where}: field 'trainer_kwargs' is not an object")
    if not manifest["experts"]:
        raise MoEFormatError(f"{where}: the expert list is empty")
    for i, entry in enumerate(manifest["experts"]):
        _check_entry(entry, i, manifest["context_dim"], where)
    return manifest


def _check_entry(entry: Any, i: int, context_dim: int, where: str) -> None:
    """Validate ``experts[i]`` of a manifest."""
    if not isinstance(entry, dict):
        raise MoEFormatError(f"{where}: experts[{i}] is not an object")
    for key in ("name", "algo", "file"):
        if not isinstance(entry.get(key), str):
            raise MoEFormatError(f"{where}: experts[{i}].{key} missing or not a string")
    sha = entry.get("sha256")
    if "sha256" in entry and not (isinstance(sha, str) and re.fullmatch("[0-9a-f]{64}", sha)):
        raise MoEFormatError(f"{where}: experts[{i}].sha256 is not a sha256 hex digest")
    context = entry.get("context")
    if not isinstance(context, list) or not all(
        isinstance(x, int | float) and not isinstance(x, bool) for x in context
    ):
        raise MoEFormatError(f"{where}: experts[{i}].context must be a list of numbers")
    if len(context) != context_dim:
        raise MoEFormatError(
            f"{where}: experts[{i}] ({entry['name']!r}) has a context of length "
            f"{len(context)}, but context_dim is {context_dim}"
        )
