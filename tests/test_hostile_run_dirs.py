"""A run directory from anyone is safe to open, and ``--overwrite`` never deletes what is not
a run: what a run directory stores cannot choose this machine's paths (the compilation
cache), files a run appends to are never shared with another name, a final policy is read
without trusting it (sizes, headers, dtypes, finiteness), metrics and meta.json that cannot
be parsed are reported instead of crashing, values beyond float32 are refused at load,
configs are bounded, and a config.yaml edited by hand is not evaluated as if it had trained
the policy. Toy via-point task, in-process runs (compiled once per module)."""

import io
import os
import shutil
import subprocess
import time
import zipfile

import numpy as np
import pytest

from pi2jax import cli, compile_cache, config as config_lib, evaluate
from pi2jax.metrics import read_metrics

from toyrun import N_UPDATES as N, OVERRIDES, TEST_CONFIG, digest

S = 3  # run.n_sessions in OVERRIDES

pytestmark = pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")


def refused(capsys, argv, status=2, main=cli.main):
    """Run a command line; it must exit ``status`` with one line on stderr (returned)."""
    assert main([*map(str, argv)]) == status
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    return err


def set_config_field(run, section, field, value):
    data = config_lib.to_dict(config_lib.load(run / "config.yaml"))
    data[section][field] = value
    (run / "config.yaml").write_text(config_lib.dump(config_lib.from_mapping(data)))


# ----------------------------------------------------------------------------- the compilation cache


def test_a_run_directory_does_not_choose_the_compilation_cache(copy, tmp_path, monkeypatch, capsys):
    planted = tmp_path / "planted-cache"
    set_config_field(copy, "run", "cache_dir", str(planted))
    asked = []
    monkeypatch.setattr(compile_cache, "enable", lambda d: asked.append(d))  # what the process would turn on
    report = evaluate.evaluate_run(copy, write=False)
    assert str(planted) not in asked and asked == ["auto"]
    assert any("run.cache_dir" in n and "not used" in n for n in report["notes"])
    assert cli.main(["--resume", str(copy), f"run.n_updates={N + 1}", "--quiet"]) == 0
    assert str(planted) not in asked
    assert "run.cache_dir" in capsys.readouterr().err
    assert not planted.exists()
    # the user's own choice, on the command line, is obeyed
    asked.clear()
    evaluate.evaluate_run(copy, [f"run.cache_dir={tmp_path / 'mine'}"], write=False)
    assert asked == [str(tmp_path / "mine")]


# ----------------------------------------------------------------------------- hard links


def test_a_hard_linked_metrics_file_is_never_appended_to(copy, tmp_path, capsys):
    outside = tmp_path / "outside.jsonl"
    os.link(copy / "metrics.jsonl", outside)
    before = outside.read_bytes()
    assert cli.main(["--resume", str(copy), f"run.n_updates={N + 2}", "--quiet"]) == 0
    assert outside.read_bytes() == before  # the other name keeps the old rows
    assert os.stat(copy / "metrics.jsonl").st_nlink == 1
    assert [r["update"] for r in read_metrics(copy / "metrics.jsonl").rows] == list(range(N + 3))


def test_a_copy_made_with_hard_links_leaves_the_original_run_alone(finished, tmp_path, capsys):
    original = tmp_path / "original"
    shutil.copytree(finished, original)
    twin = tmp_path / "twin"
    subprocess.run(["cp", "-al", str(original), str(twin)], check=True)
    (twin / ".lock").unlink()  # a copy of a run without its lock: every other file shares the original's
    before = digest(original)
    assert cli.main(["--resume", str(twin), f"run.n_updates={N + 1}", "--quiet"]) == 0
    assert digest(original) == before
    assert len(read_metrics(twin / "metrics.jsonl").rows) == N + 2


# ----------------------------------------------------------------------------- final_policy.npz


def npz(**arrays):
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    return buf.getvalue()


def good_arrays(run):
    with np.load(run / "final_policy.npz") as z:
        return {k: z[k] for k in z.files}


def npy_member(header_shape, dtype="<f8", data=b""):
    """An .npy file whose header claims ``header_shape``, followed by ``data``."""
    header = "{'descr': '%s', 'fortran_order': False, 'shape': %r, }" % (dtype, tuple(header_shape))
    header = header.ljust(118) + "\n"
    return b"\x93NUMPY\x01\x00" + len(header).to_bytes(2, "little") + header.encode() + data


def test_a_deflate_bomb_is_refused_before_it_is_unpacked(copy, capsys):
    arrays = good_arrays(copy)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as zf:
        for k, v in arrays.items():
            if k != "theta":
                b = io.BytesIO()
                np.save(b, v)
                zf.writestr(f"{k}.npy", b.getvalue())
        with zf.open("theta.npy", "w", force_zip64=True) as f:  # 64 MB of zeros, about 64 kB on disk
            shape = (S, 1, 2, 4 << 20)
            f.write(npy_member(shape))
            zero = bytes(8 << 20)
            for _ in range(8):
                f.write(zero)
    assert len(buf.getvalue()) < 1 << 20
    (copy / "final_policy.npz").write_bytes(buf.getvalue())
    err = refused(capsys, [copy], main=evaluate.main)
    assert "final_policy.npz" in err and "unpacks to" in err


@pytest.mark.parametrize("what, member, needle", [
    ("a header claiming 1e12 values", npy_member((1000, 1000, 1000, 1000)), "header claims shape"),
    ("a 0-d theta", npy_member(()), "not 4 axes"),
    ("an object array", npy_member((S, 1, 2, 4), dtype="|O"), "dtype"),
])
def test_a_final_policy_header_that_lies_is_refused_in_one_line(copy, capsys, what, member, needle):
    arrays = good_arrays(copy)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("theta.npy", member)
        zf.writestr("goal.npy", npy_member(arrays["goal"].shape, data=arrays["goal"].astype("<f8").tobytes()))
    (copy / "final_policy.npz").write_bytes(buf.getvalue())
    err = refused(capsys, [copy], main=evaluate.main)
    assert "final_policy.npz" in err and needle in err, (what, err)


def test_a_final_policy_that_is_not_finite_is_refused(copy, capsys):
    arrays = good_arrays(copy)
    arrays["theta"] = arrays["theta"].copy()
    arrays["theta"][0, 0, 0, 0] = np.nan
    (copy / "final_policy.npz").write_bytes(npz(**arrays))
    err = refused(capsys, [copy], main=evaluate.main)
    assert "theta" in err and "non-finite" in err


# ----------------------------------------------------------------------------- metrics and meta.json


def test_a_huge_integer_in_a_metrics_row_is_a_damaged_line_not_a_traceback(copy, capsys):
    with open(copy / "metrics.jsonl", "a") as f:
        f.write('{"update": 7, "trials": ' + "9" * 5001 + ', "cost": [1, 2, 3]}\n')
    read = read_metrics(copy / "metrics.jsonl")
    assert any("line 8" in p and "too long" in p for p in read.problems)
    assert cli.main(["--resume", str(copy), f"run.n_updates={N + 1}", "--quiet"]) == 0
    err = capsys.readouterr().err
    assert "Traceback" not in err and "line 8" in err


def test_a_deeply_nested_meta_json_is_written_anew(copy, capsys):
    (copy / "meta.json").write_text("[" * 100_000)
    assert cli.main(["--resume", str(copy), f"run.n_updates={N + 1}"]) == 0
    err = capsys.readouterr().err
    assert "meta.json could not be read (nested too deeply)" in err and "Traceback" not in err


# ----------------------------------------------------------------------------- magnitudes


def test_noise_beyond_float32_is_refused_at_load(tmp_path, capsys):
    out = tmp_path / "run"
    err = refused(capsys, [TEST_CONFIG, *OVERRIDES, "exploration.shape_noise=[1e300]", "--out-dir", out])
    assert "exploration.shape_noise[0]" in err and "out of range" in err
    err = refused(capsys, [TEST_CONFIG, *OVERRIDES, "exploration.shape_noise=[1e25]", "--out-dir", out])
    assert "exploration.shape_noise" in err and "variance overflows float32" in err
    assert not out.exists()


def test_a_policy_that_diverges_stops_the_run_without_a_nan_row(tmp_path, capsys):
    out = tmp_path / "run"
    err = refused(capsys, [TEST_CONFIG, *OVERRIDES, "exploration.shape_noise=[1e19]", "--out-dir", out, "--quiet"],
                  status=1)
    assert "diverged" in err and "not finite" in err
    rows = read_metrics(out / "metrics.jsonl").rows
    assert [r["update"] for r in rows] == [0] and np.all(np.isfinite(rows[0]["cost"]))
    assert sorted(os.listdir(out / "checkpoints")) == ["0"]


# ----------------------------------------------------------------------------- sizes


def test_a_config_above_its_size_limit_is_refused_unparsed(tmp_path, capsys):
    big = tmp_path / "big.yaml"
    text = open(TEST_CONFIG).read() + "junk: [" + ", ".join(["1"] * 600_000) + "]\n"  # about 1.8 MB
    big.write_text(text)
    t0 = time.perf_counter()
    err = refused(capsys, [big, "--out-dir", tmp_path / "run"])
    assert "big.yaml" in err and "more than the 1048576" in err
    assert time.perf_counter() - t0 < 30  # refused unparsed (a parse of it takes about a minute)
    err = refused(capsys, [TEST_CONFIG, "name=" + "x" * (1 << 20), "--out-dir", tmp_path / "run"])
    assert "overrides hold" in err


def test_a_huge_config_yaml_in_a_run_directory_is_refused_unread(copy, capsys):
    os.truncate(copy / "config.yaml", 2 << 30)  # sparse: 2 GB that take no room on disk
    err = refused(capsys, [copy], main=evaluate.main)
    assert "config.yaml" in err and "more than" in err
    err = refused(capsys, ["--resume", copy, f"run.n_updates={N + 1}"])
    assert "config.yaml" in err and "more than" in err


# ----------------------------------------------------------------------------- --overwrite


def test_overwrite_refuses_a_folder_that_is_not_a_run(tmp_path, capsys):
    project = tmp_path / "project"
    (project / "src").mkdir(parents=True)
    (project / "data").mkdir()
    (project / "checkpoints").mkdir()
    (project / "src" / "important.py").write_text("print('my work')\n")
    (project / "data" / "train.csv").write_text("a,b\n1,2\n")
    (project / "checkpoints" / "model.pt").write_bytes(b"weights")
    (project / "config.yaml").write_text("lr: 0.1\n")
    before = digest(project)
    err = refused(capsys, [TEST_CONFIG, *OVERRIDES, "--out-dir", project, "--overwrite"])
    assert "refusing to overwrite" in err and "not a pi2jax run" in err
    assert digest(project) == before
    assert sorted(os.listdir(tmp_path)) == ["project"]  # nothing set aside or left beside it


@pytest.mark.parametrize("plant", ["src/important.py", "checkpoints/model.pt"])
def test_overwrite_refuses_a_run_holding_files_pi2jax_never_writes(copy, capsys, plant):
    (copy / plant).parent.mkdir(exist_ok=True)
    (copy / plant).write_text("mine\n")
    before = digest(copy)
    err = refused(capsys, [TEST_CONFIG, *OVERRIDES, "--out-dir", copy, "--overwrite"])
    assert "not a pi2jax run" in err and os.path.basename(os.path.dirname(plant) or plant) in err
    assert digest(copy) == before


def test_overwrite_still_replaces_a_run(copy, capsys):
    assert cli.main([TEST_CONFIG, *OVERRIDES, "run.n_updates=2", "--out-dir", str(copy), "--overwrite", "--quiet"]) == 0
    assert [r["update"] for r in read_metrics(copy / "metrics.jsonl").rows] == [0, 1, 2]
    assert not [n for n in os.listdir(copy.parent) if n.startswith(".run.")]  # the old run is gone once replaced


# ----------------------------------------------------------------------------- config.yaml edited


def test_a_config_yaml_edited_to_another_task_is_not_evaluated(copy, capsys):
    set_config_field(copy, "env", "name", "goal_target")
    err = refused(capsys, [copy], main=evaluate.main)
    assert "env.name" in err and "not the config its checkpoint" in err
    set_config_field(copy, "env", "name", "viapoint")
    assert evaluate.main([str(copy), "--no-write"]) == 0  # restored: evaluated
