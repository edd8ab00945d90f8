"""rbmc.config sits at the side of the package layering: loading and validating any shipped config
(physics cross-checks included) imports rbmc.models' types and nothing downstream."""

import json
import subprocess
import sys

DOWNSTREAM = ("rbmc.wrench", "rbmc.plan", "rbmc.sim", "rbmc.mc", "rbmc.results", "rbmc.dash", "rbmc.commands",
              "rbmc.workspace")


def test_config_imports_only_models():
    code = ("import json, sys\n"
            "from rbmc.config import load_config\n"
            "for p in ('configs/smoke.toml', 'configs/paper/physics.toml', 'configs/paper/fig6.toml'):\n"
            "    load_config(p)\n"
            "print(json.dumps(sorted(m for m in sys.modules if m.startswith('rbmc.'))))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    mods = json.loads(out.strip().splitlines()[-1])
    assert "rbmc.models.physics" in mods  # PhysicsOptions, which checks the [physics] combination
    assert not [m for m in mods if m.startswith(DOWNSTREAM)], mods
