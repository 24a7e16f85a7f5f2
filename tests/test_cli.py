import json
import subprocess
import sys
from pathlib import Path

import cv2
import h5py
import numpy as np
import pytest
from click.testing import CliRunner

from gridnav.cli import main

COMMANDS = ["info", "validate", "annotate", "card", "preview", "export", "import-zhu", "render-scene", "merge",
            "import-real", "train", "evaluate", "plot-policy", "demo", "data", "drive", "experiment",
            "experiment table", "experiment ablation", "experiment noise"]


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.mark.parametrize("command", [None] + COMMANDS)
def test_help(command):
    result = run(*(command.split() if command else []), "--help")
    assert result.exit_code == 0, result.output
    assert "Usage:" in result.output


def test_help_does_not_import_heavy_modules():
    code = ("import sys; from gridnav.cli import main\n"
            "heavy = [m for m in ('numpy', 'h5py', 'cv2', 'torch', 'mujoco', 'scipy') if m in sys.modules]\n"
            "print(','.join(heavy))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


def test_the_data_toolkit_imports_neither_the_trainer_nor_torch_nor_mujoco():
    code = ("import sys, gridnav.dataset, gridnav.validate, gridnav.env, gridnav.preview, gridnav.zhu2017\n"
            "import gridnav.cli\n"
            "print(','.join(m for m in ('torch', 'mujoco', 'merlin', 'matplotlib') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""


@pytest.mark.parametrize(("module", "args", "extra"), [
    ("torch", ["train", "--data", "x.h5", "--out", "r"], "train"),
    ("torch", ["evaluate", "."], "train"),
    ("mujoco", ["render-scene", "scene.xml", "-o", "o.h5"], "render"),
])
def test_a_command_whose_extra_is_missing_says_which_to_install(tmp_path, module, args, extra):
    (tmp_path / "scene.xml").write_text("<mujoco/>")
    (tmp_path / "x.h5").write_bytes(b"")
    code = f"import sys; sys.modules[{module!r}] = None\nfrom gridnav.cli import console; console()"
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=tmp_path)
    assert out.returncode == 1, out.stderr
    assert out.stderr.strip().splitlines() == [out.stderr.strip()], out.stderr  # one line, no traceback
    assert f"pip install 'gridnav[{extra}]'" in out.stderr


def test_info(grid_file):
    result = run("info", grid_file)
    assert result.exit_code == 0, result.output
    assert "tiny (sim)" in result.output and "gaussian, ratio 0.1" in result.output
    facts = json.loads(run("info", grid_file, "--json").output)
    assert facts["states"] == 28 and facts["cells"] == 7 and facts["views_per_state"] == 2
    assert facts["image_width"] == 8 and facts["schema_version"] == "1.2"
    assert facts["file_size_bytes"] == grid_file.stat().st_size


def test_validate_exit_codes(grid_file, tmp_path):
    assert run("validate", grid_file).exit_code == 0
    broken = tmp_path / "broken.h5"
    broken.write_bytes(grid_file.read_bytes())
    with h5py.File(broken, "r+") as f:
        f["observations/valid"][0, 0] = False
        f.attrs["source"] = "film"
    result = run("validate", grid_file, broken)
    assert result.exit_code == 1
    lines = [line for line in result.output.splitlines() if line.startswith(str(broken))]
    assert len(lines) == 1 and "source is 'film'" in lines[0]
    assert f"{grid_file}: valid" in result.output


def test_preview(grid_file, tmp_path):
    out = tmp_path / "p.png"
    result = run("preview", grid_file, "-o", out)
    assert result.exit_code == 0, result.output
    image = cv2.imread(str(out))
    assert image is not None and image.shape[0] > 100 and image.shape[1] > 200


def test_export_import(grid_file, tmp_path):
    zhu = tmp_path / "zhu.h5"
    assert run("export", "--format", "zhu2017", grid_file, "-o", zhu).exit_code == 0
    back = tmp_path / "back.h5"
    result = run("import-zhu", zhu, "-o", back, "--fovy", 60, "--license", "MIT", "--url", "https://example.org/z")
    assert result.exit_code == 0, result.output
    assert "28 states, grid step 0.5 m" in result.output
    assert run("validate", back).exit_code == 0
    with h5py.File(back) as f:
        provenance = json.loads(f.attrs["provenance"])
    assert provenance["command"].endswith("import-zhu") and provenance["options"]["fovy"] == "60.0"
    assert len(provenance["input_sha256"]) == 64
    with h5py.File(back) as f:  # the dataset card given to the converter
        assert (f.attrs["license"], f.attrs["url"]) == ("MIT", "https://example.org/z")


def _bad_files(tmp_path, grid_file):
    text = tmp_path / "notes.h5"
    text.write_text("not hdf5")
    cut = tmp_path / "cut.h5"
    cut.write_bytes(grid_file.read_bytes()[:5000])
    other = tmp_path / "other.h5"
    with h5py.File(other, "w") as f:
        f.attrs["schema"] = "robomimic"
    v2 = tmp_path / "v2.h5"
    v2.write_bytes(grid_file.read_bytes())
    with h5py.File(v2, "r+") as f:
        f.attrs["schema_version"] = "2.0"
    absurd = tmp_path / "absurd.h5"
    absurd.write_bytes(grid_file.read_bytes())
    with h5py.File(absurd, "r+") as f:
        shape = (28, 10**6, 8, 8, 3)
        del f["observations/rgb"]
        f.create_dataset("observations/rgb", shape=shape, dtype=np.uint8, chunks=(1, 1, 8, 8, 3))
    out_of_range = tmp_path / "range.h5"
    out_of_range.write_bytes(grid_file.read_bytes())
    with h5py.File(out_of_range, "r+") as f:
        f["graph/next_state"][0, 0] = 99
    return {text: "not an HDF5 file", cut: "truncated or corrupt", other: "not a gridnav grid file",
            v2: "newer than what this gridnav reads", absurd: "chunks were written",
            out_of_range: "must hold -1 or a state"}


@pytest.mark.parametrize("command", ["info", "validate", "preview", "export"])
def test_bad_input_is_a_clean_error(tmp_path, grid_file, command):
    for path, message in _bad_files(tmp_path, grid_file).items():
        extra = {"preview": ["-o", tmp_path / "p.png"], "export": ["--format", "zhu2017", "-o", tmp_path / "z.h5"]}
        result = run(command, path, *extra.get(command, []))
        assert result.exit_code == 1, (path, result.output)
        assert isinstance(result.exception, SystemExit), result.exception
        assert str(path) in result.output and "Traceback" not in result.output
        assert message in result.output, (path, result.output)
        assert not (tmp_path / "p.png").exists() and not (tmp_path / "z.h5").exists()


def test_output_path_errors(grid_file, tmp_path):
    result = run("preview", grid_file, "-o", tmp_path / "missing" / "p.png")
    assert result.exit_code == 2 and "does not exist" in result.output
    result = run("export", "--format", "zhu2017", grid_file, "-o", tmp_path)
    assert result.exit_code == 2 and "is a folder" in result.output


@pytest.mark.slow
def test_console_script_exit_status(grid_file, tmp_path):
    text = tmp_path / "x.h5"
    text.write_text("nope")
    out = subprocess.run([sys.executable, "-m", "gridnav.cli", "info", str(text)], capture_output=True, text=True)
    assert out.returncode == 1
    assert out.stderr.startswith("Error: ") and str(text) in out.stderr and "Traceback" not in out.stderr


def test_the_readme_layout_table_names_every_top_level_entry():
    root = Path(__file__).resolve().parents[1]
    tracked = subprocess.run(["git", "ls-files"], cwd=root, capture_output=True, text=True)
    if tracked.returncode:
        pytest.skip("not a git checkout")
    entries = {line.split("/")[0] for line in tracked.stdout.splitlines()}
    readme = (root / "README.md").read_text()
    table = readme.split("## Layout", 1)[1].split("\n## ", 1)[0]
    named = {path.strip().strip("`").rstrip("/").split("/")[0] for row in table.splitlines() if row.startswith("| `")
             for path in row.split("|")[1].split(",")}
    assert named == entries, f"README's layout table: missing {entries - named}, stale {named - entries}"


def test_one_name_per_concept_old_spellings_hidden_and_the_data_tail_out_of_the_usage():
    import click

    from gridnav.cli import hidden_alias

    for command, shown, hidden in (("drive", "--env-index", "--env "), ("plot-policy", "--env-index", "--env ")):
        text = CliRunner().invoke(main, [command, "--help"]).output
        assert shown in text and hidden not in text, text
    for command in ("evaluate", "train", "experiment table", "experiment ablation"):
        usage = CliRunner().invoke(main, [*command.split(), "--help"]).output.splitlines()[0]
        assert "FILES" not in usage and "MORE_DATA" not in usage, usage

    @click.command()
    @click.option("--env-index", type=int)
    @hidden_alias("--env", "env_index", type=int)
    def probe(env_index):
        click.echo(f"env_index={env_index}")

    assert CliRunner().invoke(probe, ["--env", "2"]).output == "env_index=2\n"
    assert CliRunner().invoke(probe, ["--env-index", "3"]).output == "env_index=3\n"
    both = CliRunner().invoke(probe, ["--env", "2", "--env-index", "3"])
    assert both.exit_code == 2 and "old spelling of --env-index" in both.output
    assert "--env " not in CliRunner().invoke(probe, ["--help"]).output
