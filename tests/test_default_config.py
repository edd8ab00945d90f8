"""One source of truth for the default config: the file shipped in the package
(rbmc/config/default.toml) is what `rbmc run` evaluates without a config, configs/default.toml is
that file, it is the paper's Fig. 7 study (configs/paper/fig7.toml) except name and output, and a
non-editable build ships it."""

import os
import shutil
import subprocess
import sys
import zipfile
from importlib.resources import files

import pytest

from rbmc.config import load_config
from rbmc.mc.run import cell_hash

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIGS = os.path.join(ROOT, "configs")
SHIPPED = files("rbmc.config").joinpath("default.toml")


def _as(cfg, **keys):
    """The config with top-level keys replaced (name, output, physics, ...)."""
    return cfg.model_copy(update=keys)


def test_configs_default_is_the_shipped_file():
    with open(os.path.join(CONFIGS, "default.toml"), "rb") as f:
        assert f.read() == SHIPPED.read_bytes()


def test_no_config_resolves_to_configs_default_toml(monkeypatch, tmp_path):
    # The CLI path itself: capture the config `rbmc run` (no CONFIG) hands to the evaluator.
    from rbmc.cli import main

    seen = []

    class Captured(Exception):
        pass

    def fake_run(cfg, output, **kw):
        seen.append(cfg)
        raise Captured

    monkeypatch.setattr("rbmc.mc.run.run", fake_run)
    with pytest.raises(Captured):
        main(["run", "--output", str(tmp_path / "never"), "--no-progress"])
    (cli_cfg,) = seen
    file_cfg = load_config(os.path.join(CONFIGS, "default.toml"))
    assert cli_cfg == load_config(None) == file_cfg
    assert cell_hash(cli_cfg) == cell_hash(file_cfg)
    assert (cli_cfg.name, cli_cfg.output) == ("default", "runs/default")


def test_default_is_the_paper_fig7_study():
    default = load_config(None)
    fig7 = load_config(os.path.join(CONFIGS, "paper", "fig7.toml"))
    assert (fig7.name, fig7.output) == ("fig7", "runs/fig7")
    assert cell_hash(fig7) != cell_hash(default)  # name is in the hash: the test below is not vacuous
    same = _as(fig7, name=default.name, output=default.output)
    assert same == default and cell_hash(same) == cell_hash(default)
    # The paper's model (issue 17): site quality from the limit surface, cones unchecked, the
    # original code's noise guidance, 10 caves x 1000 tasks.
    assert default.planning.quality == "limit-surface" and default.evaluation.cone_check is False
    assert default.evaluation.strength == "limit-surface"
    assert default.tasks.wrench_std == [1.0, 1.0, 1.0, 0.3, 0.3, 0.3] and default.planning.time_limit == 300
    assert (default.caves.count, default.caves.sites, default.tasks.trials, default.tasks.count) == (10, 20, 1000, 1)


def test_physics_study_is_fig7_with_physics_on():
    fig7 = load_config(os.path.join(CONFIGS, "paper", "fig7.toml"))
    phys = load_config(os.path.join(CONFIGS, "paper", "physics.toml"))
    assert phys.physics.enabled
    assert _as(phys, name=fig7.name, output=fig7.output, physics=fig7.physics) == fig7


def test_overrides_apply_on_top_of_the_shipped_default():
    cfg = load_config(None, ["tasks.trials=7"])
    assert cfg.tasks.trials == 7 and cfg.planning.quality == "limit-surface" and cfg.name == "default"


@pytest.mark.slow
def test_wheel_ships_the_default_config(tmp_path):
    # A non-editable build, as `pip install .` makes it (build isolation: pyproject's setuptools):
    # the wheel holds rbmc/config/default.toml, and rbmc imported from the unpacked wheel (nowhere
    # near configs/) loads it as the no-config default.
    src = tmp_path / "src"  # build from a copy: pip builds in-tree (build/, *.egg-info)
    shutil.copytree(ROOT, src, symlinks=True, ignore=shutil.ignore_patterns(
        ".git", "runs", "results", "build", "*.egg-info", "__pycache__", ".pytest_cache", ".venv*"))
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(src), "--no-deps", "-q",
                    "-w", str(wheels)], check=True, cwd=tmp_path, timeout=300,
                   env={**os.environ, "PIP_NO_INPUT": "1"})
    (wheel,) = wheels.glob("rbmc-*.whl")
    site = tmp_path / "site"
    with zipfile.ZipFile(wheel) as z:
        assert z.read("rbmc/config/default.toml") == SHIPPED.read_bytes()
        z.extractall(site)
    code = ("import rbmc, sys; from rbmc.config import load_config; from rbmc.mc.run import cell_hash; "
            "assert rbmc.__file__.startswith(sys.argv[1]), rbmc.__file__; print(cell_hash(load_config(None)))")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"} | {"PYTHONPATH": str(site)}
    out = subprocess.run([sys.executable, "-c", code, str(site)], capture_output=True, text=True, cwd=tmp_path,
                         env=env, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == cell_hash(load_config(os.path.join(CONFIGS, "default.toml")))


def test_schema_defaults_differ_from_the_shipped_study_only_where_the_readme_says():
    # The README's evaluator section lists the keys a config file that leaves them out gets from the
    # schema rather than from the paper's study; a new difference must be documented there.
    from rbmc.config.schema import Config

    def flat(d, prefix=""):
        out = {}
        for k, v in d.items():
            out.update(flat(v, f"{prefix}{k}.") if isinstance(v, dict) else {f"{prefix}{k}": v})
        return out

    shipped, schema = flat(load_config(None).model_dump()), flat(Config().model_dump())
    differ = sorted(k for k in shipped if shipped[k] != schema[k])
    assert differ == ["evaluation.cone_check", "name", "planning.quality", "planning.time_limit", "tasks.wrench_std"]
    assert schema["planning.quality"] == "unit" and schema["evaluation.cone_check"] is True
    assert schema["tasks.wrench_std"][3:] == [0.1, 0.1, 0.1] and schema["planning.time_limit"] == 120.0
