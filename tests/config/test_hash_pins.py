"""The run-directory identity of the shipped configs (rbmc.mc.run.config_hash of the resolved
config) is pinned: a schema change (a new section, a new default, a changed dump) that would
orphan existing run directories and stance caches fails here. The values were computed by the
tree before the [workspace] section and the single range rule (rbmc 0.x, session 6) and are
identical after them; every sweep cell's dump of configs/bench/grid.toml was compared too."""

import pytest

from rbmc.config import expand_sweep, load_config
from rbmc.mc.run import config_hash

PINS = {"configs/smoke.toml": "a12fbf43fa0a8268", "configs/paper/fig7.toml": "f213f0b78ab7ef8f",
        "configs/paper/physics.toml": "b7f6352ba99d5825", "configs/default.toml": "4209dde17c34cdca",
        "configs/bench/grid.toml": "1744e2053a91d269"}


@pytest.mark.parametrize("path", sorted(PINS))
def test_config_hash_is_pinned(path):
    cfg = load_config(path)
    assert config_hash(cfg) == PINS[path]
    for _, cell in expand_sweep(cfg):
        assert "workspace" not in cell.model_dump(mode="json")
