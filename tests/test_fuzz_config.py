"""Random mutations of the shipped configs through the command line's validation path
(``train.py CONFIG --check``, in-process): each must either validate (exit 0) or be refused
with exit 2 and one line naming the field — never another exception. Nothing is compiled."""

import glob
import os
import string

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pi2jax import batch, cli

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIGS = sorted(glob.glob(os.path.join(REPO, "configs", "*.yaml")))
TOY = [p for p in CONFIGS if yaml.safe_load(open(p))["env"]["name"] in ("viapoint", "goal_target", "two_primitives")]
PHYSICS = [p for p in CONFIGS if p not in TOY]

pytestmark = [pytest.mark.medium, pytest.mark.filterwarnings("ignore::UserWarning")]

BAD_VALUES = st.one_of(
    st.sampled_from([None, True, False, "", "x", [], {}, [1, 2], {"a": 1}, [[1.0]], [None], 3, -1, 0, 1, 2,
                     0.5, -0.5, 1.5, 1e9, -1e9, 10**9, 2**31, -(2**31) - 1, 10**23, 1e300, 1e-300,
                     float("inf"), float("-inf"), float("nan"), "1e3", ".inf", [float("nan")], [1e9]]),
    st.integers(-10, 10**4),
    st.floats(allow_nan=True, allow_infinity=True, width=32),
    st.text(string.ascii_letters + "._-", max_size=8),
)
KEYS = st.text(string.ascii_lowercase + "_", min_size=1, max_size=10)


def leaves(d, prefix=()):
    """Every (path, value) of a nested dict, sections included."""
    for k, v in d.items():
        yield prefix + (k,), v
        if isinstance(v, dict):
            yield from leaves(v, prefix + (k,))


@st.composite
def mutated(draw, paths):
    """(YAML text, what was done, path changed or None) of a mutated shipped config."""
    path = draw(st.sampled_from(paths))
    data = yaml.safe_load(open(path))
    places = list(leaves(data))
    kind = draw(st.sampled_from(["value", "value", "value", "delete", "unknown", "text"]))
    where, _ = draw(st.sampled_from(places))
    node = data
    for k in where[:-1]:
        node = node[k]
    if kind == "value":
        node[where[-1]] = draw(BAD_VALUES)
    elif kind == "delete":
        del node[where[-1]]
    elif kind == "unknown":
        parent = node[where[-1]] if isinstance(node[where[-1]], dict) else node
        key = draw(KEYS.filter(lambda k: k not in parent))
        parent[key] = draw(BAD_VALUES)
        where = (where if parent is not node else where[:-1]) + (key,)
    text = yaml.safe_dump(data, sort_keys=False)
    if kind == "text":  # malformed YAML: a character inserted, a line repeated, or the text cut
        i = draw(st.integers(0, len(text)))
        how = draw(st.sampled_from(["insert", "repeat", "cut"]))
        if how == "insert":
            text = text[:i] + draw(st.sampled_from(list(":-[]{}'\"\t#&*!|>%@` \n"))) + text[i:]
        elif how == "repeat":
            lines = text.splitlines(keepends=True)
            j = draw(st.integers(0, len(lines) - 1))
            text = "".join(lines[: j + 1] + lines[j:])
        else:
            text = text[:i]
        where = None
    return text, kind, where


def check(tmp_path_factory, capsys, example):
    text, kind, where = example
    d = tmp_path_factory.mktemp("fuzz")
    (d / "c.yaml").write_text(text)
    compiled = len(batch._COMPILED)
    rc = cli.main([str(d / "c.yaml"), "--check", "--quiet", "--out-dir", str(d / "run")])
    err = capsys.readouterr().err.strip()
    assert len(batch._COMPILED) == compiled and not (d / "run").exists()
    assert rc in (0, 2), (rc, err)
    if rc == 2:
        assert len(err.splitlines()) == 1, err
        if where is not None:  # the field changed, or its section, is named
            assert any(str(part) in err for part in where), (where, err)
    return rc


@pytest.mark.slow  # many toy configs built and checked
@settings(max_examples=250, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(example=mutated(TOY))
def test_mutated_toy_configs(tmp_path_factory, capsys, example):
    check(tmp_path_factory, capsys, example)


@pytest.mark.slow  # builds the MJX tasks
@pytest.mark.skipif(not PHYSICS, reason="no physics configs")
# building an MJX task takes a while; the layers every task shares are fuzzed on the toy tasks
@settings(max_examples=5, deadline=None, suppress_health_check=list(HealthCheck), derandomize=True)
@given(example=mutated(PHYSICS))
def test_mutated_physics_configs(tmp_path_factory, capsys, example):
    check(tmp_path_factory, capsys, example)


@pytest.mark.slow  # builds the MJX tasks
def test_shipped_configs_validate(tmp_path, capsys):
    for path in CONFIGS:
        assert cli.main([path, "--check", "--quiet", "--out-dir", str(tmp_path / "run")]) == 0, capsys.readouterr().err
