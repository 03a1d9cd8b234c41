"""Strict experiment configs: every bad key or value is a ConfigError naming the field,
raised before anything is run or written."""

import dataclasses
import os

import jax.numpy as jnp
import pytest
import yaml

from pi2jax import config as C
from pi2jax import dmp, learner, tasks, trainer
from pi2jax.strict import ConfigError
from pi2jax.tasks import toy

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TEST_CONFIG = os.path.join(REPO, "configs", "test_viapoint.yaml")


def base():
    with open(TEST_CONFIG) as f:
        return yaml.safe_load(f)


def read(name):
    """A config file of configs/ as plain YAML (no defaults, no checks)."""
    with open(os.path.join(REPO, "configs", name)) as f:
        return yaml.safe_load(f)


class _BadShapeTask(toy.PointTask):
    def initial_policy(self):
        p = super().initial_policy()
        return p._replace(theta=jnp.zeros(p.theta.shape[:-1] + (p.theta.shape[-1] + 1,)))


tasks.register("test_bad_shape", lambda o: _BadShapeTask(toy.PointConfig(**o), "test_bad_shape"))


@pytest.mark.slow  # builds the MJX tasks too
def test_all_configs_in_repo_build():
    for name in sorted(os.listdir(os.path.join(REPO, "configs"))):
        if not name.endswith(".yaml"):
            continue
        cfg = C.load(os.path.join(REPO, "configs", name))
        try:
            C.build(cfg)
        except ConfigError as e:
            if "unknown task" in str(e):
                continue  # an env package that is not installed here
            raise


@pytest.mark.parametrize("axis", ["x", "y"])
def test_grasp_k5_is_the_paper_grasp_with_five_trials(axis):
    """configs/grasp_{x,y}_k5.yaml differ from the paper's grasp_x / grasp_y (K = 2) only in
    K, their name and their run directory."""
    base, k5 = read(f"grasp_{axis}.yaml"), read(f"grasp_{axis}_k5.yaml")
    assert k5["learner"]["n_trials"] == 5 and base["learner"]["n_trials"] == 2
    assert (k5["name"], k5["run"]["out_dir"]) == (f"grasp_{axis}_k5", f"runs/grasp_{axis}_k5")
    for d in (base, k5):
        d["learner"].pop("n_trials"), d.pop("name"), d["run"].pop("out_dir")
    assert k5 == base


@pytest.mark.parametrize("name, k", [("grasp_y_k10", 10), ("grasp_y_k20", 20)])
def test_grasp_y_variants_are_grasp_y_with_more_trials_and_slower_decay(name, k):
    """configs/grasp_y_k10.yaml and grasp_y_k20.yaml (more motions per update than the
    paper's grasp_y) differ from grasp_y only in K, the decay, their name and their run directory."""
    base, var = read("grasp_y.yaml"), read(f"{name}.yaml")
    assert (var["learner"]["n_trials"], var["learner"]["decay"]) == (k, 0.95)
    assert (base["learner"]["n_trials"], base["learner"]["decay"]) == (2, 0.85)  # the paper's
    assert (var["name"], var["run"]["out_dir"]) == (name, f"runs/{name}")
    for d in (base, var):
        d["learner"].pop("n_trials"), d["learner"].pop("decay"), d.pop("name"), d["run"].pop("out_dir")
    assert var == base  # it builds: test_all_configs_in_repo_build


def test_learner_section_is_derived_from_learner_config():
    fields = lambda cls: {f.name: (f.default, f.type) for f in dataclasses.fields(cls)}  # noqa: E731
    lc = {k: v for k, v in fields(learner.LearnerConfig).items() if k not in ("dmp", "n_primitives")}
    assert {k: v[0] for k, v in fields(C.LearnerSection).items()} == {k: v[0] for k, v in lc.items()}
    assert C.LearnerSection().learner_config(dmp.DmpConfig(n_dims=2), 3).n_primitives == 3
    with pytest.raises(ConfigError, match="unknown config key 'learner.n_trails'; did you mean 'learner.n_trials'"):
        C.from_mapping({**base(), "learner": {"n_trails": 3}})


def test_yaml_floats_without_a_dot_and_duplicate_keys(tmp_path):
    cfg = C.load(TEST_CONFIG, ["learner.eliteness=2e1"])
    assert cfg.learner.eliteness == 20.0
    cfg = C.load(TEST_CONFIG, ["learner.temperature=1e30"])  # beside eliteness: refused (tests/test_first_hour.py)
    assert cfg.learner.temperature == 1e30
    path = tmp_path / "c.yaml"
    path.write_text(open(TEST_CONFIG).read() + "name: again\n")
    with pytest.raises(ConfigError, match="duplicate key 'name'"):
        C.load(path)


def test_round_trip_and_overrides():
    cfg = C.load(TEST_CONFIG, ["learner.n_trials=7", "run.n_sessions=3", "exploration.shape_noise=[1.5]", "learner.temperature=null"])
    assert cfg.learner.n_trials == 7 and cfg.run.n_sessions == 3
    assert cfg.exploration.shape_noise == (1.5,) and cfg.learner.temperature is None
    again = C.from_mapping(yaml.safe_load(C.dump(cfg)))
    assert again == cfg
    exp = C.build(cfg)
    assert exp.noise.shape.shape == (1, 2) and float(exp.noise.shape[0, 0]) == 1.5
    assert exp.config.env["n_basis"] == 5  # env completed with the task's resolved fields


def test_nested_noise_per_primitive():
    d = base()
    d["env"] = {"name": "two_primitives", "n_basis": 5, "dt": 0.02}
    d["exploration"] = {"shape_noise": [[1.0], [2.0]], "goal_noise": [0.1]}
    exp = C.build(C.from_mapping(d))
    assert exp.noise.shape.tolist() == [[1.0, 1.0], [2.0, 2.0]]
    assert exp.noise.goal.tolist() == [[0.1, 0.1], [0.1, 0.1]]


BAD = [
    # (overrides, text the message must contain)
    (["lerner.n_trials=5"], "'lerner'"),
    (["learner.n_trails=5"], "learner.n_trials"),
    (["run.n_update=5"], "run.n_updates"),
    (["env.n_basiss=5"], "env.n_basis"),
    (["learner.n_trials=ten"], "learner.n_trials"),
    (["learner.n_trials=1"], "n_trials"),
    (["learner.strategy=shap"], "strategy"),
    (["learner.reuse=all"], "reuse"),
    (["learner.decay=0"], "decay"),
    (["learner.decay=1.5"], "decay"),
    (["learner.eliteness=0"], "eliteness"),
    (["learner.temperature=-1"], "temperature"),
    (["learner.control_cost=-1"], "control_cost"),
    (["exploration.shape_noise=[-1.0]"], "shape_noise"),
    (["exploration.goal_noise=[.nan]"], "goal_noise"),
    (["exploration.shape_noise=3"], "shape_noise"),
    (["run.n_updates=0"], "run.n_updates"),
    (["run.n_sessions=0"], "run.n_sessions"),
    (["run.checkpoint_every=0"], "run.checkpoint_every"),
    (["run.seed=1.5"], "run.seed"),
    (["env.dt=-0.1"], "env"),
    (["env.name=viapont"], "'viapoint'"),
    (["learner.eliteness=.inf"], "learner.eliteness"),
    (["learner.temperature=.nan"], "learner.temperature"),
    (["env.acc_weight=-.inf"], "env.acc_weight"),
    (["learner.reuse=best", "learner.n_reuse=6"], "learner.n_reuse"),
    (["run.seed=2147483648"], "run.seed"),
    (["run.out_dir=' '"], "run.out_dir"),
]


@pytest.mark.parametrize("overrides,needle", BAD)
def test_bad_values_name_the_field(tmp_path, overrides, needle):
    out = tmp_path / "run"
    with pytest.raises(ConfigError, match=None) as e:
        trainer.train(base(), out_dir=out, overrides=overrides)
    assert needle in str(e.value), str(e.value)
    assert not out.exists()


@pytest.mark.parametrize(
    "section,value,needle",
    [
        ("exploration", {"shape_noise": [1.0, 2.0]}, "noise groups"),  # 2 values, 1 group
        ("exploration", {"shape_noise": [[1.0], [2.0]]}, "P = 1"),  # 2 rows, P = 1
        ("exploration", {"goal_noise": [0.0]}, "exploration.shape_noise"),  # missing
        ("env", {"name": "test_bad_shape"}, "initial policy theta"),  # policy B != DMP B
        ("env", [1, 2], "env"),
        ("learner", {"dmp": 3}, "learner.dmp"),
    ],
)
def test_bad_structure_names_the_field(tmp_path, section, value, needle):
    d = base()
    d[section] = value
    out = tmp_path / "run"
    with pytest.raises(ConfigError) as e:
        trainer.train(d, out_dir=out)
    assert needle in str(e.value), str(e.value)
    assert not out.exists()


def test_bad_override_syntax():
    with pytest.raises(ConfigError, match="dotted.key=value"):
        C.load(TEST_CONFIG, ["learner.n_trials"])
    with pytest.raises(ConfigError, match="not a section"):
        C.load(TEST_CONFIG, ["name.sub=1"])


def test_missing_config_file():
    with pytest.raises(ConfigError, match="does not exist"):
        C.load("no/such/config.yaml")


def test_enumerations_are_literal_types_of_the_modes_the_code_checks():
    """The config fields with a fixed set of values are ``Literal`` types (strict loading
    names the allowed values), and their values are the modes the code accepts."""
    import typing

    from pi2jax import exploration, pi2
    from pi2jax.learner_types import OPTIMIZERS, REUSE_MODES

    hints = typing.get_type_hints(learner.LearnerConfig)
    for field, modes in (("strategy", pi2.STRATEGIES), ("reuse", REUSE_MODES), ("decay_of", exploration.DECAY_OF),
                         ("weighting", pi2.WEIGHTINGS), ("covariance", exploration.COVARIANCE_MODES),
                         ("optimizer", OPTIMIZERS)):
        assert typing.get_args(hints[field]) == tuple(modes), field
    run = typing.get_type_hints(C.RunConfig)
    assert typing.get_args(run["evaluation"]) == C.EVALUATION_MODES and typing.get_args(run["backend"]) == C.BACKENDS
    with pytest.raises(ConfigError, match=r"learner.strategy: 'seq' is not one of \['shape', 'goal', 'greedy', 'sequence'\]"):
        C.load(os.path.join(REPO, "configs", "test_viapoint.yaml"), ["learner.strategy=seq"])


def test_a_run_config_without_a_field_whose_default_changed_reads_as_it_was_made():
    """A run's config.yaml from before ``learner.decay_of`` existed was made with the std
    decay; read as a run's config it says so, read as a new config it takes the default."""
    path = os.path.join(REPO, "configs", "test_viapoint.yaml")
    assert C.load(path).learner.decay_of == "variance"
    assert C.load(path, recorded=True).learner.decay_of == "std"
    assert C.load(path, ["learner.decay_of=variance"], recorded=True).learner.decay_of == "variance"
    assert C.as_recorded({"name": "x", "learner": {"decay_of": "variance"}})["learner"]["decay_of"] == "variance"
