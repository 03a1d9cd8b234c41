"""Configs cannot exhaust memory or slip past the checks: YAML alias bombs are refused while
the file is read, quoted values are cut short, merge keys read as ``yaml.safe_load`` reads
them, and true/false is never a number. Fast: the toy config, no MJX."""

import os
import subprocess
import sys
import time

import pytest
import yaml

from pi2jax import config as C
from pi2jax import strict
from pi2jax.strict import ConfigError

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TEST_CONFIG = os.path.join(REPO, "configs", "test_viapoint.yaml")
LONG = "x" * 100_000

HEAD = "name: bomb\nenv: {name: viapoint, n_basis: 5, dt: 0.02}\nexploration: {shape_noise: [20.0]}\n"


def bomb(levels: int, size: int | None = None) -> str:
    """The "billion laughs": ``levels`` anchors, each a list of nine aliases of the one before
    (9**levels values once expanded), in a config's wrong-typed field (its message would
    quote them all); padded with a comment to ``size`` bytes."""
    names = "abcdefghijklmnop"[:levels]
    rows = ['    - &a ["lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol", "lol"]']
    rows += [f"    - &{n} [{', '.join(['*' + p] * 9)}]" for p, n in zip(names, names[1:])]
    text = HEAD + "learner:\n  strategy:\n" + "\n".join(rows) + "\n"
    if size is not None:
        pad = size - len(text.encode()) - len("#\n")
        assert pad >= 0
        text += "#" + "." * pad + "\n"
        assert len(text.encode()) == size
    return text


def write(tmp_path, text: str, name: str = "c.yaml") -> str:
    path = tmp_path / name
    path.write_text(text)
    return str(path)


def one_line_error(call) -> str:
    """The ConfigError ``call()`` raises: one line, short."""
    with pytest.raises(ConfigError) as e:
        call()
    msg = str(e.value)
    assert "\n" not in msg and len(msg) < 500, msg
    return msg


# --- alias bombs ---------------------------------------------------------------------------


@pytest.mark.parametrize("levels, size", [(9, 712), (7, 626)])
def test_alias_bomb_refused_at_once(tmp_path, levels, size):
    path = write(tmp_path, bomb(levels, size))
    start = time.perf_counter()
    msg = one_line_error(lambda: C.load(path))
    assert time.perf_counter() - start < 1.0  # generous: it is refused after a few hundred nodes
    assert "alias" in msg and path in msg, msg
    start = time.perf_counter()
    with pytest.raises(yaml.YAMLError, match="aliases expand"):
        strict.parse_yaml(bomb(levels))
    assert time.perf_counter() - start < 1.0


def test_alias_bomb_in_an_override_refused():
    rows = ["&a [lol, lol, lol, lol, lol, lol, lol, lol, lol]"]
    rows += [f"&{n} [{', '.join(['*' + p] * 9)}]" for p, n in zip("abcdefgh", "bcdefghi")]
    start = time.perf_counter()
    msg = one_line_error(lambda: C.load(TEST_CONFIG, [f"learner.strategy=[{', '.join(rows)}]"]))
    assert time.perf_counter() - start < 1.0
    assert msg.startswith("override learner.strategy: cannot parse") and "aliases expand" in msg, msg


def test_one_long_string_repeated_by_aliases_refused(tmp_path):
    text = HEAD + f"learner:\n  strategy: [&s {LONG}, {', '.join(['*s'] * 20)}]\n"
    msg = one_line_error(lambda: C.load(write(tmp_path, text)))
    assert "characters of text" in msg, msg


@pytest.mark.parametrize(
    "text, needle",
    [
        ("a: &a [1, *a]\n", "recursive alias"),
        ("a: " + "[" * 500 + "]" * 500 + "\n", "nested more than"),  # was a RecursionError
        ("a0: &a0 [1]\n" + "".join(f"a{i}: &a{i} [*a{i - 1}]\n" for i in range(1, 150)), "aliases included"),
        ("a: " + "1" * 5000 + "\n", "integer of 5000 characters"),  # was a ValueError of int()
    ],
    ids=["recursive", "deep", "alias-chain", "long-int"],
)
def test_other_hostile_yaml_is_a_one_line_config_error(tmp_path, text, needle):
    assert needle in one_line_error(lambda: C.load(write(tmp_path, text)))


def test_ordinary_anchors_and_aliases_still_work(tmp_path):
    text = HEAD.replace("exploration: {shape_noise: [20.0]}", "exploration: {shape_noise: &n [20.0], goal_noise: *n}")
    text += "learner: {n_trials: &k 5, strategy: shape}\nrun: {n_updates: *k, n_sessions: 2}\n"
    cfg = C.load(write(tmp_path, text))
    assert cfg.exploration.goal_noise == cfg.exploration.shape_noise == (20.0,)
    assert cfg.run.n_updates == cfg.learner.n_trials == 5
    reused = "a: &a {x: [1, 2, 3], y: [4, 5]}\n" + "".join(f"b{i}: *a\n" for i in range(100))
    assert strict.parse_yaml(reused) == yaml.safe_load(reused)


# --- merge keys and duplicate keys ---------------------------------------------------------

MERGES = [
    "base: &b {x: 1, y: 2}\nm: {<<: *b, y: 3}\n",
    "a: &a {x: 1}\nb: &b {x: 2, y: 2}\nm: {<<: [*a, *b], z: 0}\n",
    "a: &a {x: 1, y: 1}\nb: &b {<<: *a, y: 2}\nm:\n  <<: *b\n  z: 3\n",
    "m:\n  y: 0\n  <<: {x: 1, y: 1}\n",  # explicit keys win wherever the merge key stands
    "l: [&a {x: 1}, {<<: *a, y: 2}, *a]\n",
    "'<<': 1\n",  # a quoted << is an ordinary key
]


@pytest.mark.parametrize("text", MERGES)
def test_merge_keys_read_as_safe_load_reads_them(text):
    assert strict.parse_yaml(text) == yaml.safe_load(text)


def test_merge_key_in_a_config_section(tmp_path):
    text = HEAD + "learner:\n  <<: &l {n_trials: 7, strategy: goal, decay: 0.5}\n  strategy: shape\n"
    text += "run:\n  <<: {n_updates: 3, seed: 4}\n"
    cfg = C.load(write(tmp_path, text))
    assert (cfg.learner.n_trials, cfg.learner.strategy, cfg.learner.decay) == (7, "shape", 0.5)
    assert (cfg.run.n_updates, cfg.run.seed) == (3, 4)


@pytest.mark.parametrize(
    "text, key",
    [
        ("x: 1\nx: 2\n", "'x'"),
        ("a: &a {x: 1}\nm: {<<: *a, y: 1, y: 2}\n", "'y'"),
        ("a: &a {x: 1}\nb: &b {y: 1}\nm: {<<: *a, <<: *b}\n", "'<<'"),
        ("m: {1: a, 1.0: b}\n", "1.0"),
    ],
)
def test_duplicate_keys_still_refused(text, key):
    with pytest.raises(yaml.YAMLError, match=f"duplicate key {key}"):
        strict.parse_yaml(text)


def test_duplicate_key_in_a_config_section(tmp_path):
    text = HEAD + "learner:\n  <<: {n_trials: 7}\n  strategy: shape\n  strategy: goal\n"
    assert "duplicate key 'strategy'" in one_line_error(lambda: C.load(write(tmp_path, text)))


# --- long values in messages ---------------------------------------------------------------


@pytest.mark.parametrize(
    "override, field",
    [
        (f"learner.n_trials={LONG}", "learner.n_trials"),
        (f"learner.strategy={LONG}", "strategy"),
        (f"run.evaluation={LONG}", "run.evaluation"),
        (f"exploration.shape_noise={LONG}", "exploration.shape_noise"),
        (f"name=[{', '.join(['1'] * 5_000)}]", "name"),
        (f"env={LONG}", "env"),
        (f"{LONG}=1", "unknown config key"),
        (f"learner.{LONG}=1", "unknown config key 'learner.xxx"),
    ],
    ids=lambda v: v[:30],
)
def test_long_value_gives_a_short_message_naming_the_field(override, field):
    msg = one_line_error(lambda: C.load(TEST_CONFIG, [override]))
    assert field in msg, msg


def test_long_value_from_a_yaml_file(tmp_path):
    path = write(tmp_path, open(TEST_CONFIG).read().replace("n_trials: 5", f"n_trials: {LONG}"))
    msg = one_line_error(lambda: C.load(path))
    assert msg.startswith("learner.n_trials: expected an integer, got 'xxx") and "(100002 characters)" in msg, msg


def test_long_task_name_is_cut_when_the_task_is_built():
    cfg = C.load(TEST_CONFIG, [f"env.name={LONG}"])
    assert "env.name: unknown task" in one_line_error(lambda: C.build(cfg))


def test_short_repr_and_clip():
    assert strict.short_repr("abc") == "'abc'"
    cut = strict.short_repr(LONG)
    assert cut.startswith("'xxx") and cut.endswith("... (100002 characters)") and len(cut) < 250
    assert strict.clip("a" * 10, 4) == "aaaa... (10 characters)"
    assert strict.short_repr(10**5000) == "<int too large to show>"  # repr() itself refuses


# --- true/false is never a number ----------------------------------------------------------


@pytest.mark.parametrize("value", ["true", "false"])
@pytest.mark.parametrize(
    "field", ["learner.decay", "learner.eliteness", "learner.temperature", "learner.control_cost", "learner.min_refresh"]
)
def test_booleans_refused_for_number_fields(field, value):
    msg = one_line_error(lambda: C.load(TEST_CONFIG, [f"{field}={value}"]))
    assert msg.startswith(f"{field}: expected a number") and msg.endswith(f"got {value.title()}"), msg


def test_decay_true_from_a_yaml_file(tmp_path):
    path = write(tmp_path, open(TEST_CONFIG).read().replace("decay: 0.95", "decay: true"))
    msg = one_line_error(lambda: C.load(path))
    assert msg.startswith("learner.decay: expected a number") and "True" in msg, msg


def test_decay_still_takes_numbers_and_schedules():
    assert C.load(TEST_CONFIG, ["learner.decay=1"]).learner.decay == 1.0
    assert strict.from_dict(C.LearnerSection, {"decay": abs}).decay is abs  # from Python: a schedule


def test_literal_and_dict_fields_refuse_booleans_too():
    import dataclasses
    from typing import Literal

    @dataclasses.dataclass(frozen=True)
    class Probe:
        level: Literal[0, 1] = 0
        weights: dict[str, float] = dataclasses.field(default_factory=dict)

    assert strict.from_dict(Probe, {"level": 1, "weights": {"a": 2}}) == Probe(1, {"a": 2.0})
    with pytest.raises(ConfigError, match="level: True is not one of"):
        strict.from_dict(Probe, {"level": True})
    with pytest.raises(ConfigError, match="weights.a: expected a number, got True"):
        strict.from_dict(Probe, {"weights": {"a": True}})


# --- through the command line ---------------------------------------------------------------


@pytest.mark.medium
def test_train_check_refuses_a_bomb_with_one_line(tmp_path):
    path = write(tmp_path, bomb(9, 712))
    start = time.perf_counter()
    p = subprocess.run(
        [sys.executable, os.path.join(REPO, "train.py"), path, "--check"],
        capture_output=True, text=True, timeout=120, cwd=tmp_path,
    )
    assert p.returncode == 2, p.stderr
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and "aliases expand" in lines[0] and len(lines[0]) < 500, p.stderr
    assert time.perf_counter() - start < 60  # importing JAX is most of it


def test_learner_config_refuses_decay_true_from_python():
    from pi2jax import dmp, learner

    with pytest.raises(ValueError, match="decay must be gamma in"):
        learner.LearnerConfig(dmp=dmp.DmpConfig(n_dims=1), decay=True)
    assert learner.LearnerConfig(dmp=dmp.DmpConfig(n_dims=1), decay=1).decay == 1


def test_the_known_tasks_of_a_message_are_cut_to_a_line():
    many = [f"task_{i:04d}_with_a_long_name" for i in range(200)]
    text = strict.name_list(many)
    assert text.startswith("task_0000_with_a_long_name, ") and text.endswith("more") and len(text) < 260
    assert strict.name_list(["a", "b"]) == "a, b"
