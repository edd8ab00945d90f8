"""Copy each results/ARCHIVAL.toml entry into the JSON it describes, under the key "archival"
(kind, reason, made, regenerate), so that a file made by an older rbmc says itself why it is kept.
Only that key is written; every measured value stays as the script that made it wrote it.
tests/test_results_fresh.py checks that the two agree.

    python experiments/mark_archival.py
"""

from __future__ import annotations

import json
import os
import tomllib

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FIELDS = ("kind", "made", "reason", "regenerate")


def archival_mark(entry: dict) -> dict:
    """The part of a manifest entry that the JSON carries."""
    return {k: entry[k] for k in FIELDS if k in entry}


def main() -> None:
    with open(os.path.join(ROOT, "results", "ARCHIVAL.toml"), "rb") as f:
        manifest = tomllib.load(f).get("archival", {})
    for rel, entry in sorted(manifest.items()):
        if not rel.endswith(".json"):
            continue
        path = os.path.join(ROOT, rel)
        with open(path) as f:
            data = json.load(f)
        data["archival"] = archival_mark(entry)
        with open(path, "w") as f:
            json.dump(data, f, indent=1)
            f.write("\n")
        print(f"marked {rel} ({entry['kind']})")


if __name__ == "__main__":
    main()
