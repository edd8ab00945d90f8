"""The workspace-study config loader and CLI: the shipped config loads, bad input names the field."""

import pytest

from rbmc.cli import main
from rbmc.workspace.study import load_config


def test_fig6_config_loads():
    cfg = load_config("configs/paper/fig6.toml")
    assert cfg["caves"]["count"] >= 3 and cfg["grid"]["spacing"] == 1.0
    names = [n for n, _ in cfg["variants"]]
    assert names == ["paper", "cones", "full"]
    full = dict(cfg["variants"])["full"]
    assert full.cone and full.cave == "body" and full.max_reach == 20.0


@pytest.mark.parametrize("text, field", [
    ("[grid]\nspacing = 0.0\n", "grid.spacing"),
    ("[grid]\nlimits = [[0, 1], [0, 1]]\n", "grid.limits"),
    ("[caves]\ncount = 0\n", "caves.count"),
    ("[caves]\ncolour = 1\n", "caves: unknown key"),
    ("[[variants]]\nname = 'x'\ncave = 'inside'\n", r"variants\[0\]\.options\.cave"),
])
def test_bad_config_names_the_field(tmp_path, text, field):
    p = tmp_path / "bad.toml"
    p.write_text(text)
    with pytest.raises(ValueError, match=field):
        load_config(p)


def test_cli_turns_bad_config_into_exit_2(tmp_path, capsys):
    p = tmp_path / "bad.toml"
    p.write_text("[grid]\nspacing = -1.0\n")
    assert main(["workspace", str(p)]) == 2
    assert "grid.spacing" in capsys.readouterr().err
