"""Tasks, task sets, samplers and `resolve_tasks` (reef_sb3.tasks)."""

from __future__ import annotations

import importlib
import math
import pickle
import re

import numpy as np
import pytest

from reef_sb3.tasks import (
    GRID_COLOURS,
    ORGANISM_TYPES,
    CurrentSampler,
    Task,
    TaskSet,
    auv_task_set,
    available_task_sets,
    check_finite,
    resolve_tasks,
    task_set,
    validate_context,
)

BUILTIN = ["reef_auv/train", "reef_auv/test", "reef_grid/train", "reef_grid/test"]
DYNAMIC = "reef_auv/dynamic"  # ours: tested in test_currents.py


# ------------------------------------------------------------------------------------------
# Built-in task sets: exactly docs/design.md's
# ------------------------------------------------------------------------------------------
def test_builtin_names_are_listed():
    assert sorted(available_task_sets()) == sorted([*BUILTIN, DYNAMIC])


@pytest.mark.parametrize(
    "name, n_tasks, dim",
    [(BUILTIN[0], 20, 7), (BUILTIN[1], 17, 7), (BUILTIN[2], 4, 6), (BUILTIN[3], 2, 6)],
)
def test_builtin_sizes(name, n_tasks, dim):
    ts = task_set(name)
    assert ts.name == name
    assert len(ts) == n_tasks
    assert ts.context_dim == dim
    assert ts.contexts.shape == (n_tasks, dim) and ts.contexts.dtype == np.float32
    assert len(set(ts.names)) == n_tasks


def test_auv_train_contexts():
    ts = task_set("reef_auv/train")
    currents = {"north": (0, 0.5), "east": (0.5, 0), "south": (0, -0.5), "west": (-0.5, 0)}
    currents["none"] = (0, 0)
    assert set(ts.names) == {f"{c}/{o}" for c in currents for o in ORGANISM_TYPES}
    for cur, (cx, cy) in currents.items():
        for k, org in enumerate(ORGANISM_TYPES):
            mask = np.eye(4)[k]
            expected = np.array([cx, cy, 0.0, *mask], dtype=np.float32)
            np.testing.assert_array_equal(ts.get(f"{cur}/{org}").context, expected)


def test_auv_test_contexts():
    ts = task_set("reef_auv/test")
    h = 0.5 / math.sqrt(2.0)
    currents = {"north_east": (h, h), "south_east": (h, -h), "north_west": (-h, h)}
    currents["south_west"] = (-h, -h)
    expected_names = {f"{c}/{o}" for c in currents for o in ORGANISM_TYPES} | {"none/all"}
    assert set(ts.names) == expected_names
    for cur, (cx, cy) in currents.items():
        ctx = ts.get(f"{cur}/green").context
        np.testing.assert_allclose(ctx[:3], [cx, cy, 0.0], atol=1e-7)
        np.testing.assert_array_equal(ctx[3:], [0, 0, 1, 0])
        assert np.hypot(ctx[0], ctx[1]) == pytest.approx(0.5, abs=1e-6)
    np.testing.assert_array_equal(ts.get("none/all").context, [0, 0, 0, 1, 1, 1, 1])


def test_grid_sets_use_the_papers_colour_order():
    assert GRID_COLOURS == ("red", "blue", "green", "yellow", "purple", "grey")
    train, test = task_set("reef_grid/train"), task_set("reef_grid/test")
    assert train.names == ("red", "green", "yellow", "grey")
    assert test.names == ("blue", "purple")
    for task in [*train, *test]:
        np.testing.assert_array_equal(task.context, np.eye(6)[GRID_COLOURS.index(task.name)])


def test_auv_task_set_other_magnitude():
    ts = auv_task_set("test", magnitude=1.0)
    assert np.hypot(*ts.get("south_west/red").context[:2]) == pytest.approx(1.0, abs=1e-6)
    base = task_set("reef_auv/test")
    np.testing.assert_allclose(ts.contexts[:, :2], 2 * base.contexts[:, :2], atol=1e-6)
    np.testing.assert_array_equal(ts.contexts[:, 2:], base.contexts[:, 2:])  # c_z and masks
    assert auv_task_set("train") == task_set("reef_auv/train")  # the file, at 0.5 m/s
    with pytest.raises(ValueError, match="split"):
        auv_task_set("validation")
    with pytest.raises(ValueError, match="magnitude must be in"):
        auv_task_set("train", magnitude=6.0)


def test_unknown_task_set_lists_valid_names():
    with pytest.raises(ValueError) as err:
        task_set("reef_grid/tran")
    for name in BUILTIN:
        assert name in str(err.value)


# ------------------------------------------------------------------------------------------
# Task and TaskSet
# ------------------------------------------------------------------------------------------
def test_task_is_hashable_readonly_float32():
    a = Task("red", [1, 0, 0, 0, 0, 0])
    b = Task("red", np.eye(6)[0])
    assert a == b and hash(a) == hash(b) and len({a, b}) == 1
    assert a != Task("red", [0, 1, 0, 0, 0, 0]) and a != Task("blue", [1, 0, 0, 0, 0, 0])
    assert a.context.dtype == np.float32 and a.context.shape == (6,)
    with pytest.raises(ValueError):
        a.context[0] = 5.0
    with pytest.raises(AttributeError):
        a.name = "blue"  # frozen


@pytest.mark.parametrize("bad", [[np.nan, 0.0], [np.inf, 1.0], [], [[1.0, 0.0]], ["a", "b"]])
def test_task_rejects_bad_contexts(bad):
    with pytest.raises(ValueError, match="task 'x'"):
        Task("x", bad)


def test_check_finite_and_validate_context():
    with pytest.raises(ValueError, match=r"indices \[1\]"):
        check_finite(np.array([0.0, np.nan]), "ctx")
    with pytest.raises(ValueError, match="length 3, expected length 7"):
        validate_context([1, 2, 3], 7)
    out = validate_context([1, 2, 3], 3)
    assert out.dtype == np.float32


def test_taskset_errors():
    with pytest.raises(ValueError, match="empty"):
        TaskSet("nothing", [])
    with pytest.raises(ValueError, match="empty"):
        TaskSet("nothing", {})
    with pytest.raises(ValueError, match="mixes context lengths"):
        TaskSet("mixed", [Task("a", [1.0, 0.0]), Task("b", [1.0, 0.0, 0.0])])
    with pytest.raises(ValueError, match="duplicate"):
        TaskSet("dupe", [Task("a", [1.0]), Task("a", [2.0])])
    with pytest.raises(ValueError, match="non-finite"):
        TaskSet("nan", {"a": [np.nan]})


def test_taskset_from_dict_sequence_and_lookup():
    ts = TaskSet("mine", {"a": [1, 0], "b": [0, 1]})
    assert isinstance(ts[0], Task) and ts[1].name == "b" and len(ts) == 2
    assert list(ts) == [ts.get("a"), ts.get("b")]
    assert ts == TaskSet("mine", [Task("a", [1, 0]), Task("b", [0, 1])])
    with pytest.raises(KeyError, match=r"\['a', 'b'\]"):
        ts.get("c")


def test_taskset_yaml_round_trip(tmp_path):
    ts = TaskSet("my/set", {"slow/red": [0.1, 0.2, 0, 1, 0, 0, 0], "x": [0, 0, 0, 0, 0, 0, 1]})
    path = tmp_path / "set.yaml"
    ts.to_yaml(path)
    assert TaskSet.from_yaml(path) == ts
    (tmp_path / "empty.yaml").write_text("name: e\ntasks: {}\n")
    with pytest.raises(ValueError, match="empty"):
        TaskSet.from_yaml(tmp_path / "empty.yaml")


def test_taskset_sample_is_uniform_and_seeded():
    ts = task_set("reef_auv/train")
    draws = [ts.sample(np.random.default_rng(0)).name for _ in range(3)]
    assert len(set(draws)) == 1  # same seed, same draw
    rng = np.random.default_rng(1)
    counts = {n: 0 for n in ts.names}
    n = 20_000
    for _ in range(n):
        counts[ts.sample(rng).name] += 1
    expected = n / len(ts)
    # 5 sigma of a binomial(n, 1/20) count
    tol = 5 * math.sqrt(n * (1 / 20) * (19 / 20))
    assert all(abs(c - expected) < tol for c in counts.values()), counts


# ------------------------------------------------------------------------------------------
# CurrentSampler
# ------------------------------------------------------------------------------------------
def test_current_sampler_ranges_and_names():
    sampler = CurrentSampler(magnitude=(0.2, 0.6), direction_deg=(30.0, 60.0))
    rng = np.random.default_rng(0)
    organisms = set()
    pattern = re.compile(r"current\((\d+\.\d\d)m/s@(\d+)deg\)/(\w+)")
    for _ in range(400):
        task = sampler.sample(rng)
        ctx = task.context
        assert ctx.shape == (7,) and ctx[2] == 0.0
        speed = float(np.hypot(ctx[0], ctx[1]))
        assert 0.2 - 1e-6 <= speed <= 0.6 + 1e-6
        bearing = math.degrees(math.atan2(ctx[0], ctx[1])) % 360.0  # 0 = north (+y)
        assert 30.0 - 1e-3 <= bearing <= 60.0 + 1e-3
        m = pattern.fullmatch(task.name)
        assert m is not None, task.name
        assert float(m.group(1)) == pytest.approx(speed, abs=0.006)
        assert int(m.group(2)) == pytest.approx(bearing, abs=0.51)
        org = m.group(3)
        np.testing.assert_array_equal(ctx[3:], np.eye(4)[ORGANISM_TYPES.index(org)])
        organisms.add(org)
    assert organisms == set(ORGANISM_TYPES)


def test_current_sampler_fixed_parts_and_reproducible():
    sampler = CurrentSampler(magnitude=0.5, direction_deg=90.0, organisms="all")
    task = sampler.sample(np.random.default_rng(3))
    np.testing.assert_allclose(task.context, [0.5, 0, 0, 1, 1, 1, 1], atol=1e-7)
    assert task.name == "current(0.50m/s@90deg)/all"
    mask = CurrentSampler(organisms=[0, 1, 1, 0]).sample(np.random.default_rng(0))
    assert mask.name.endswith("/blue+green")
    choice = CurrentSampler(organisms=["red", [0, 0, 0, 1]])
    names = {choice.sample(np.random.default_rng(s)).name.rsplit("/", 1)[1] for s in range(40)}
    assert names == {"red", "black"}
    a = [CurrentSampler().sample(np.random.default_rng(7)) for _ in range(2)]
    assert a[0] == a[1]
    assert CurrentSampler().sample(np.random.default_rng(8)) != a[0]


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"organisms": "purple"}, "unknown organism"),
        ({"organisms": [0, 0, 0, 0]}, "at least one"),
        ({"organisms": []}, "at least one"),
        ({"magnitude": (0.5, 0.1)}, "low <= high"),
        ({"magnitude": -0.1}, ">= 0"),
        ({"direction_deg": (0, np.nan)}, "finite"),
    ],
)
def test_current_sampler_errors(kwargs, match):
    with pytest.raises(ValueError, match=match):
        CurrentSampler(**kwargs)


# ------------------------------------------------------------------------------------------
# resolve_tasks
# ------------------------------------------------------------------------------------------
def test_resolve_tasks_inputs(tmp_path):
    assert resolve_tasks(None, 6) is None
    assert resolve_tasks("reef_grid/train", 6) == task_set("reef_grid/train")
    ts = TaskSet("mine", {"a": [1, 0, 0, 0, 0, 0]})
    assert resolve_tasks(ts, 6) is ts
    assert resolve_tasks([ts[0]], 6)[0] == ts[0]
    assert resolve_tasks(ts[0], 6)[0] == ts[0]
    assert resolve_tasks({"a": [1, 0, 0, 0, 0, 0]}, 6)[0] == ts[0]
    path = tmp_path / "mine.yaml"
    ts.to_yaml(path)
    assert resolve_tasks(str(path), 6) == ts
    assert resolve_tasks(path, 6) == ts
    sampler = resolve_tasks(CurrentSampler(), 7)
    assert sampler.sample(np.random.default_rng(0)).context.shape == (7,)


def test_resolve_tasks_wrong_length_names_task():
    with pytest.raises(ValueError, match=r"task 'north/red' has a context of length 7.*length 6"):
        resolve_tasks("reef_auv/train", context_dim=6)
    with pytest.raises(ValueError, match=r"length 7.*expects length 6"):
        resolve_tasks(CurrentSampler(), context_dim=6)

    class Bad:  # a sampler that does not declare its context length
        def sample(self, rng):
            return Task("short", [1.0, 2.0])

    checked = resolve_tasks(Bad(), context_dim=7)
    with pytest.raises(ValueError, match=r"task 'short' has a context of length 2.*length 7"):
        checked.sample(np.random.default_rng(0))


def test_resolve_tasks_unknown_name_and_type():
    with pytest.raises(ValueError, match=re.escape(str(available_task_sets()))):
        resolve_tasks("reef_grid/everything", 6)
    with pytest.raises(TypeError):
        resolve_tasks(42, 6)
    with pytest.raises(ValueError, match="empty"):
        resolve_tasks([], 6)


# ------------------------------------------------------------------------------------------
# The package reef_sb3.tasks (formerly the module reef_sb3/tasks.py)
# ------------------------------------------------------------------------------------------
SUBMODULES = ["contexts", "task", "auv", "builtin", "resolve"]
DYNAMIC_OPTIONS = {"tau": 30.0, "sigma": 0.25}  # reef_auv/dynamic's current variation

# A Task pickled by the former module, written opcode by opcode (protocol 2's NEWOBJ, the
# rest protocol 0's text opcodes): the class as the global ``reef_sb3.tasks Task``, then the
# state __setstate__ reads (name, context as a list of floats, options).
OLD_TASK_PICKLE = (
    b"\x80\x02creef_sb3.tasks\nTask\n)\x81"  # reef_sb3.tasks.Task.__new__(Task)
    b"}(Vname\nVnorth/red\n"
    b"Vcontext\n(F0.0\nF0.5\nF0.0\nF1.0\nF0.0\nF0.0\nF0.0\nl"
    b"Voptions\n}(Vcurrent_variation\n}(Vtau\nF30.0\nVsigma\nF0.25\nuuu"
    b"b."  # BUILD: Task.__setstate__(state); STOP
)


def test_a_pickle_written_by_hand_with_the_former_class_path_loads():
    task = pickle.loads(OLD_TASK_PICKLE)
    expected = Task("north/red", [0, 0.5, 0, 1, 0, 0, 0], {"current_variation": DYNAMIC_OPTIONS})
    assert type(task) is Task and task == expected
    assert task.context.dtype == np.float32 and not task.context.flags.writeable
    assert TaskSet("mine", [task]).get("north/red") is task


@pytest.mark.parametrize("protocol", [2, pickle.HIGHEST_PROTOCOL])
def test_pickles_that_name_the_former_module_still_load(monkeypatch, protocol):
    """Objects pickled before the split name their classes ``reef_sb3.tasks.<name>``: pickle
    them with the classes' ``__module__`` set back to ``reef_sb3.tasks``, then load them with
    the classes as they are."""
    import reef_sb3.tasks as tasks

    grid = task_set("reef_grid/train")
    objects = {
        "task": Task("north/red", [0, 0.5, 0, 1, 0, 0, 0], {"current_variation": DYNAMIC_OPTIONS}),
        "set": task_set(DYNAMIC),
        "grid": grid,
        "sampler": CurrentSampler(magnitude=(0.1, 0.4), organisms=["red", "all"]),
        "checked": resolve_tasks(CurrentSampler(), 7),
    }
    classes = [Task, TaskSet, CurrentSampler, tasks._CheckedSampler]
    for cls in classes:
        monkeypatch.setattr(cls, "__module__", "reef_sb3.tasks")
    payload = pickle.dumps(objects, protocol=protocol)
    monkeypatch.undo()
    assert all(cls.__module__.startswith("reef_sb3.tasks.") for cls in classes)
    assert b"reef_sb3.tasks" in payload and b"reef_sb3.tasks." not in payload
    loaded = pickle.loads(payload)

    assert type(loaded["checked"]) is tasks._CheckedSampler
    assert loaded["task"] == objects["task"] and loaded["task"].options == objects["task"].options
    assert loaded["set"] == objects["set"] and loaded["set"].get("east/red").options
    assert loaded["grid"] == grid and loaded["grid"].contexts.tolist() == grid.contexts.tolist()
    for name in ("set", "sampler", "checked"):  # the same draws from the same seeds
        assert loaded[name].sample(np.random.default_rng(3)) == objects[name].sample(
            np.random.default_rng(3)
        ), name
    assert resolve_tasks(loaded["set"], 7) is loaded["set"]


@pytest.mark.parametrize("module", SUBMODULES)
def test_each_submodule_documents_and_defines_its_names(module):
    """Each module of the package documents itself and defines what it exports; the package
    re-exports all of it, and names every module in its docstring."""
    import reef_sb3.tasks as tasks

    mod = importlib.import_module(f"reef_sb3.tasks.{module}")
    assert mod.__doc__ and mod.__all__
    assert f":mod:`~reef_sb3.tasks.{module}`" in tasks.__doc__
    for name in mod.__all__:
        obj = getattr(mod, name)
        if callable(obj):  # defined here, not imported from a sibling
            assert obj.__module__ == mod.__name__, name
        assert getattr(tasks, name) is obj, name


def test_the_package_exports_its_modules_names_and_no_more():
    import reef_sb3.tasks as tasks

    names = [n for m in SUBMODULES for n in importlib.import_module(f"reef_sb3.tasks.{m}").__all__]
    assert sorted(tasks.__all__) == sorted(names) and len(set(names)) == len(names)
    assert tasks.task_set is task_set and tasks.available_task_sets() == available_task_sets()
