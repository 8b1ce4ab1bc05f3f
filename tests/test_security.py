"""Files that could run code are refused before they do (SECURITY.md).

Each proof of concept writes a marker file when its code runs; every test checks that the
file is refused with a message naming it, and that no marker appears.
"""

from __future__ import annotations

import base64
import contextlib
import hashlib
import io
import json
import pickle
import sys
import zipfile
from collections import OrderedDict
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import gymnasium as gym
import pytest
import yaml

import reef_sb3  # noqa: F401  (registers the env ids)
from reef_sb3.ddqn import DDQN
from reef_sb3.moe import MixtureOfExperts, MoEFormatError
from reef_sb3.moe import artefact as artefact_module
from reef_sb3.safe_yaml import UnsafeYAMLError, load_run_yaml
from reef_sb3.tasks import task_set
from reef_sb3.wrappers import ContextObservation
from reef_sb3.zoo import enjoy as zoo_enjoy
from reef_sb3.zoo import train as zoo_train

ENV = "ReefGrid-Fixed-v0"


POC_MODULE = "reef_poc_module"
"""A module that :func:`payloads` writes: importing it creates the marker."""


def payloads(marker: Path) -> dict[str, str]:
    """YAML values that create ``marker`` when yaml's unsafe loader builds them (``name``:
    once :data:`POC_MODULE` is importable, see :func:`poc_module`)."""
    return {
        "os.system": f'!!python/object/apply:os.system ["touch {marker}"]',
        "builtins.open": f'!!python/object/apply:builtins.open ["{marker}", "w"]',
        "name": f"!!python/name:{POC_MODULE}.anything",
    }


@pytest.fixture
def poc_module(tmp_path, monkeypatch) -> Iterator[Path]:
    """Make :data:`POC_MODULE` importable (it creates ``tmp_path / "MARKER"``); the marker."""
    marker = tmp_path / "MARKER"
    code = f"open({str(marker)!r}, 'w').close()\nanything = None\n"
    (tmp_path / f"{POC_MODULE}.py").write_text(code)
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.delitem(sys.modules, POC_MODULE, raising=False)
    yield marker
    sys.modules.pop(POC_MODULE, None)


# ------------------------------------------------------------------------------------------
# YAML of a run folder
# ------------------------------------------------------------------------------------------
def test_run_yaml_reads_what_rl_zoo3_writes(tmp_path):
    # rl_zoo3's ExperimentManager._save_config: yaml.dump of an OrderedDict
    saved = OrderedDict(
        algo="ddqn",
        env=ENV,
        env_kwargs={"context": (0.0, 1.0), "nested": OrderedDict(a=[1, 2])},
        gym_packages=["reef_sb3"],
        hyperparams=None,
    )
    path = tmp_path / "args.yml"
    path.write_text(yaml.dump(saved))
    assert "!!python/object/apply:collections.OrderedDict" in path.read_text()
    assert "!!python/tuple" in path.read_text()
    assert load_run_yaml(path) == dict(saved)


@pytest.mark.parametrize(
    ("payload", "tag"),
    [
        ("os.system", "!!python/object/apply:os.system"),
        ("builtins.open", "!!python/object/apply:builtins.open"),
        ("name", f"!!python/name:{POC_MODULE}.anything"),
    ],
)
def test_run_yaml_refuses_python_tags(tmp_path, poc_module, payload, tag):
    path = tmp_path / "config.yml"
    text = f"policy: MlpPolicy\nenv_kwargs:\n  seed: {payloads(poc_module)[payload]}\n"
    path.write_text(text)
    with pytest.raises(UnsafeYAMLError) as info:
        load_run_yaml(path)
    assert str(info.value).startswith(f"{path}, line 3: refused the YAML tag {tag!r}: ")
    assert "\n" not in str(info.value) and not poc_module.exists()

    yaml.load(text, Loader=yaml.UnsafeLoader)  # control: the payload is live
    assert poc_module.exists()


def write_run(run: Path, extra: dict[str, str] | None = None) -> Path:
    """A reef-train run folder ``run/<env>/{args,config}.yml`` as rl_zoo3 writes it, with
    ``extra[file]`` (YAML text) appended to a file."""
    params = run / ENV
    params.mkdir(parents=True)
    files = {
        "args.yml": OrderedDict(algo="ddqn", env=ENV, n_timesteps=100, seed=0),
        "config.yml": OrderedDict(n_timesteps=100),
    }
    for name, content in files.items():
        (params / name).write_text(yaml.dump(content) + (extra or {}).get(name, ""))
    return run


@pytest.mark.parametrize("file", ["args.yml", "config.yml"])
def test_reef_train_resume_refuses_code_in_the_run_folder(tmp_path, capsys, file):
    marker = tmp_path / "MARKER"
    # rl_zoo3 writes a list of [key, value] pairs: add one whose value runs code
    evil = f"  - - evil\n    - {payloads(marker)['os.system']}\n"
    run = write_run(tmp_path / "run", {file: evil})

    with pytest.raises(UnsafeYAMLError, match="refused the YAML tag '!!python/object/apply"):
        zoo_train.resume_argv(str(run), [])
    assert zoo_train.main(["--resume", str(run)]) == 2

    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(run / ENV / file) in err[0] and "os.system" in err[0]
    assert not marker.exists()


def test_reef_enjoy_refuses_code_in_args_yml(tmp_path, capsys):
    marker = tmp_path / "MARKER"
    run = write_run(tmp_path / "run")
    args_path = run / ENV / "args.yml"
    args_path.write_text(f"algo: ddqn\nenv: {payloads(marker)['builtins.open']}\n")

    with pytest.raises(SystemExit) as info:
        zoo_enjoy.main(["--run-dir", str(run)])
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert str(args_path) in err and "builtins.open" in err and len(err.splitlines()) == 1
    assert not marker.exists()


def test_reef_enjoy_reads_config_yml_safely(tmp_path):
    marker = tmp_path / "MARKER"
    stats = write_run(tmp_path / "run") / ENV
    # rl_zoo3's get_saved_hyperparams would eval this string
    (stats / "config.yml").write_text(f"normalize: \"open('{marker}', 'w')\"\n")
    assert zoo_enjoy._saved_hyperparams(str(stats))["normalize"] == f"open('{marker}', 'w')"

    (stats / "config.yml").write_text(f"env_wrapper: {payloads(marker)['os.system']}\n")
    with pytest.raises(zoo_enjoy.EnjoyError, match="config.yml, line 1: refused the YAML tag"):
        zoo_enjoy._saved_hyperparams(str(stats))
    assert not marker.exists()


# ------------------------------------------------------------------------------------------
# Mixture-of-experts artefacts
# ------------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def artefact(tmp_path_factory) -> Path:
    """A saved mixture of two untrained DDQN experts on the grid."""
    experts = []
    for task in list(task_set("reef_grid/train"))[:2]:
        env = ContextObservation(gym.make(ENV, context=task.context))
        model = DDQN("MlpPolicy", env, buffer_size=10, policy_kwargs={"net_arch": [8]})
        experts.append((task, model))
    return MixtureOfExperts(experts).save(tmp_path_factory.mktemp("moe") / "moe.zip")


def members(path: Path) -> dict[str, bytes]:
    with zipfile.ZipFile(path) as zf:
        return {name: zf.read(name) for name in zf.namelist()}


def write_zip(path: Path, files: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as zf:
        for name, data in files.items():
            zf.writestr(name, data)
    return path


def edit_manifest(files: dict[str, bytes], edit: Any, rehash: bool) -> dict[str, bytes]:
    """``files`` with ``edit(manifest)`` applied; ``rehash``: update ``manifest.sha256`` too
    (an attacker who rewrites the whole artefact)."""
    manifest = json.loads(files["manifest.json"])
    edit(manifest)
    files = {**files, "manifest.json": json.dumps(manifest).encode()}
    if rehash:
        digest = hashlib.sha256(files["manifest.json"]).hexdigest()
        files["manifest.sha256"] = f"{digest}  manifest.json\n".encode()
    return files


def evil_expert(original: bytes, marker: Path) -> bytes:
    """An SB3 zip whose ``data`` holds a pickle that creates ``marker`` when SB3 loads it."""

    class Payload:
        def __reduce__(self) -> tuple[Any, tuple[str, str]]:
            return open, (str(marker), "w")

    files = members_of(original)
    data = json.loads(files["data"])
    blob = base64.b64encode(pickle.dumps(Payload())).decode()
    data["policy_class"] = {":type:": "<class 'type'>", ":serialized:": blob}
    files["data"] = json.dumps(data).encode()
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as zf:
        for name, content in files.items():
            zf.writestr(name, content)
    return buffer.getvalue()


def members_of(data: bytes) -> dict[str, bytes]:
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        return {name: zf.read(name) for name in zf.namelist()}


def test_the_expert_payload_is_live(artefact, tmp_path):
    """Control: SB3 itself runs the payload (the tests below would otherwise prove nothing)."""
    marker = tmp_path / "MARKER"
    evil = tmp_path / "evil.zip"
    evil.write_bytes(evil_expert(members(artefact)["experts/000.zip"], marker))
    with contextlib.suppress(Exception):  # it only has to run the payload
        DDQN.load(evil)
    assert marker.exists()


def test_manifest_algo_module_is_never_imported(artefact, tmp_path, monkeypatch):
    marker = tmp_path / "MARKER"
    (tmp_path / "evil_algo.py").write_text(f"open({str(marker)!r}, 'w').close()\nAlgo = None\n")
    monkeypatch.syspath_prepend(str(tmp_path))

    def use_evil(manifest: dict[str, Any]) -> None:
        manifest["experts"][1]["algo"] = "evil_algo.Algo"

    broken = write_zip(tmp_path / "b.zip", edit_manifest(members(artefact), use_evil, True))
    for allow_unverified in (False, True):
        with pytest.raises(MoEFormatError, match=r"unknown algorithm 'evil_algo.Algo'; allowed"):
            MixtureOfExperts.load(broken, allow_unverified=allow_unverified)
    assert "evil_algo" not in sys.modules and not marker.exists()


def test_changed_expert_bytes_are_refused(artefact, tmp_path):
    files = members(artefact)
    data = bytearray(files["experts/001.zip"])
    data[len(data) // 2] ^= 0x01
    broken = write_zip(tmp_path / "b.zip", {**files, "experts/001.zip": bytes(data)})
    with pytest.raises(MoEFormatError, match=r"experts/001.zip' is corrupt: its sha256") as info:
        MixtureOfExperts.load(broken, allow_unverified=True)
    assert str(broken) in str(info.value)


@pytest.mark.parametrize(
    ("attack", "match"),
    [
        ("swap the expert", r"experts/000.zip' is corrupt: its sha256 does not match"),
        ("and its sha256", "manifest.json does not match its sha256 in manifest.sha256"),
        ("and drop the checksums", "has no manifest.sha256"),
    ],
)
def test_a_pickled_payload_in_an_expert_never_runs(artefact, tmp_path, attack, match):
    marker = tmp_path / "MARKER"
    files = members(artefact)
    files["experts/000.zip"] = evil_expert(files["experts/000.zip"], marker)
    digest = hashlib.sha256(files["experts/000.zip"]).hexdigest()
    if attack != "swap the expert":
        files = edit_manifest(files, lambda m: m["experts"][0].update(sha256=digest), False)
    if attack == "and drop the checksums":
        del files["manifest.sha256"]
        files = edit_manifest(files, lambda m: [e.pop("sha256") for e in m["experts"]], False)
    broken = write_zip(tmp_path / "b.zip", files)
    with pytest.raises(MoEFormatError, match=match) as info:
        MixtureOfExperts.load(broken)
    assert str(broken) in str(info.value)
    if attack != "and drop the checksums":  # a checksum that is there must match
        with pytest.raises(MoEFormatError, match=match):
            MixtureOfExperts.load(broken, allow_unverified=True)
    assert not marker.exists()


def test_an_artefact_without_checksums_loads_only_when_allowed(artefact, tmp_path):
    """Format version 1: no manifest.sha256, ``algo`` a dotted class path."""

    def downgrade(manifest: dict[str, Any]) -> None:
        manifest["format_version"] = 1
        for entry in manifest["experts"]:
            entry["algo"] = "reef_sb3.ddqn.ddqn.DDQN"

    files = edit_manifest(members(artefact), downgrade, False)
    del files["manifest.sha256"]
    old = write_zip(tmp_path / "old.zip", files)
    with pytest.raises(MoEFormatError, match=r"allow_unverified=True\)\.save\(path\)") as info:
        MixtureOfExperts.load(old)
    assert str(old) in str(info.value)

    MixtureOfExperts.load(old, allow_unverified=True).save(old)
    assert json.loads(members(old)["manifest.json"])["format_version"] == 2
    assert MixtureOfExperts.load(old).names == MixtureOfExperts.load(artefact).names


@pytest.mark.parametrize("cut", ["one byte", "half", "after the first expert", "directory"])
def test_a_truncated_artefact_says_so(artefact, tmp_path, cut):
    raw = artefact.read_bytes()
    with zipfile.ZipFile(artefact) as zf:
        first = zf.getinfo("experts/000.zip")
    ends = {
        "one byte": 1,
        "half": len(raw) // 2,
        "after the first expert": first.header_offset + len(first.FileHeader()) + first.file_size,
        "directory": len(raw) - 10,
    }
    truncated = tmp_path / "moe.zip"
    truncated.write_bytes(raw[: ends[cut]])
    with pytest.raises(MoEFormatError, match="truncated") as info:
        MixtureOfExperts.load(truncated)
    assert str(truncated) in str(info.value) and "missing" not in str(info.value)


def test_ddqn_load_of_a_mixture_points_to_mixture_load(artefact):
    for path in (artefact, artefact.with_suffix("")):
        with pytest.raises(MoEFormatError, match=r"MixtureOfExperts.load\(") as info:
            DDQN.load(path)
        assert str(artefact) in str(info.value)


def test_unlisted_algorithms_are_saved_only_once_registered(artefact, tmp_path, monkeypatch):
    monkeypatch.setattr(artefact_module, "_REGISTERED", {})

    class MyDDQN(DDQN):
        pass

    loaded = MixtureOfExperts.load(artefact)
    experts = [
        (c, MyDDQN.load(io.BytesIO(members(artefact)[f"experts/00{i}.zip"])))
        for i, c in enumerate(loaded.contexts)
    ]
    mine = MixtureOfExperts(experts)
    with pytest.raises(TypeError, match="not in the expert allow-list"):
        mine.save(tmp_path / "mine.zip")
    with pytest.raises(ValueError, match="'ddqn' is taken"):
        artefact_module.register_expert_algo(MyDDQN, "ddqn")

    assert artefact_module.register_expert_algo(MyDDQN) == "myddqn"
    path = mine.save(tmp_path / "mine.zip")
    assert all(type(m) is MyDDQN for m in MixtureOfExperts.load(path).experts)
