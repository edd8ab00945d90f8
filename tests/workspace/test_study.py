"""The workspace-study config (the [workspace] section of rbmc.config) and CLI: the shipped config
loads, bad input names the field."""

import pytest

from rbmc.cli import main
from rbmc.workspace.study import load_study, variant_options


def test_fig6_config_loads():
    cfg = load_study("configs/paper/fig6.toml")
    assert cfg.caves.count >= 3 and cfg.workspace.grid.spacing == 1.0
    names = [n for n, _ in variant_options(cfg.workspace)]
    assert names == ["paper", "cones", "full"]
    full = dict(variant_options(cfg.workspace))["full"]
    assert full.cone and full.cave == "body" and full.max_reach == 20.0


@pytest.mark.parametrize("text, field", [
    ("[workspace.grid]\nspacing = 0.0\n", "grid.spacing"),
    ("[workspace.grid]\nlimits = [[0, 1], [0, 1]]\n", "grid.limits"),
    ("[caves]\ncount = 0\n", "caves.count"),
    ("[caves]\ncolour = 1\n", "caves.colour: unknown key"),
    ("[[workspace.variants]]\nname = 'x'\ncave = 'inside'\n", r"workspace\.variants\.cave: .*'body'.*entry 0"),
])
def test_bad_config_names_the_field(tmp_path, text, field):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ValueError, match=field):
        load_study(p)


def test_cli_turns_bad_config_into_exit_2(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text("[workspace.grid]\nspacing = -1.0\n")
    assert main(["workspace", str(p)]) == 2
    assert "grid.spacing" in capsys.readouterr().err
