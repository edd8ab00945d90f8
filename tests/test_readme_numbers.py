"""Every results number the README quotes comes from a JSON under results/: its generated tables
equal what experiments/readme_tables.py writes from the JSONs, and each registered prose quote
holds the JSON's number."""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "experiments", "readme_tables.py")
_spec = importlib.util.spec_from_file_location("readme_tables", SCRIPT)
rt = importlib.util.module_from_spec(_spec)
sys.modules[_spec.name] = rt  # dataclasses look their module up there
_spec.loader.exec_module(rt)

with open(os.path.join(ROOT, "README.md")) as _f:
    README = _f.read()


def test_readme_tables_and_quotes_agree_with_the_results():
    found = rt.problems(README, rt.Results())
    assert not found, "\n\n".join(found)


def test_every_table_has_exactly_one_block_and_every_quote_a_source():
    names = [m.group("name") for m in rt.BLOCK.finditer(README)]
    assert sorted(names) == sorted(rt.TABLES)
    r = rt.Results()
    rt.render(README, r)
    for q in rt.QUOTES:
        assert "{}" in q.text and q.expected(r)
    assert {"results/bench/tension.json", "results/bench/tension-h100.json", "results/bench/stance.json",
            "results/bench/stance-fast-alone.json", "results/paper/fig6.json"} <= r.used


def test_a_changed_table_number_is_caught():
    i = README.index("<!-- generated: tension-throughput -->")
    row = README.index("| booms float64 |", i)
    first = README[row:].split("|")[2].strip()  # the row's first number (CPU, smallest batch)
    bad = README[:row] + README[row:].replace(first, "7.7e7", 1)
    found = rt.problems(bad, rt.Results())
    assert len(found) == 1 and "'tension-throughput' differs" in found[0] and f"+| booms float64 | {first}" in found[0]
    assert rt.render(bad, rt.Results()) == README  # --write restores it


def test_a_changed_quoted_number_is_caught():
    r = rt.Results()
    flat = " ".join(README.split())
    q = next(q for q in rt.QUOTES if q.expected(r) in README)  # one written on one line
    want = q.expected(r)
    digit = next(ch for ch in want if ch.isdigit())
    changed = want.replace(digit, "9" if digit != "9" else "8", 1)
    assert want in flat and changed != want
    found = rt.problems(README.replace(want, changed), r)
    assert found == [f"README.md does not say {want!r} ({q.source}); the quoted number must match"]


def test_a_missing_block_is_caught():
    start = README.index("<!-- generated: stance -->")
    end = README.index("<!-- /generated -->", start) + len("<!-- /generated -->")
    found = rt.problems(README[:start] + README[end:], rt.Results())
    assert any("no generated block 'stance'" in p for p in found)


def test_a_changed_json_number_and_a_missing_key_are_caught(tmp_path):
    root = tmp_path / "repo"
    shutil.copytree(os.path.join(ROOT, "results"), root / "results")
    path = root / "results" / "bench" / "tension.json"
    data = json.loads(path.read_text())
    data["jax"]["boom/float64"][0]["solves_per_s"] = 7.7e7
    path.write_text(json.dumps(data))
    found = rt.problems(README, rt.Results(str(root)))
    assert any("'tension-throughput' differs" in p for p in found)
    assert any("'performance' differs" in p and "-7.7e7" in p for p in found)
    del data["reference"]
    path.write_text(json.dumps(data))
    found = rt.problems(README, rt.Results(str(root)))
    assert "results/bench/tension.json: no reference/cable/s_per_solve (stopped at 'reference')" in found


def test_stale_sources_are_marked(tmp_path):
    root = tmp_path / "repo"
    shutil.copytree(os.path.join(ROOT, "results"), root / "results")
    shutil.copy(os.path.join(ROOT, "README.md"), root / "README.md")
    r = rt.Results(str(root))
    for rel, entry in r.archival.items():  # archival files: valid ones unmarked, historical ones marked
        assert r.mark(rel) == ("" if entry["kind"] == "valid" else rt.HISTORICAL), rel
    path = root / "results" / "bench" / "sim.json"
    data = json.loads(path.read_text())
    assert rt.Results(str(root)).mark("results/bench/sim.json") == ""  # current
    data["provenance"]["rbmc"] = "0.1.0"  # as if an older rbmc made it, and not listed as archival
    path.write_text(json.dumps(data))
    r = rt.Results(str(root))
    assert r.mark("results/bench/sim.json") == rt.STALE
    table = rt.physics_table(r)
    assert "on 2 shared CPU cores at batch" in table and table.rstrip().endswith(rt.STALE + ".")


def test_cli_check_exit_codes(tmp_path):
    bad = tmp_path / "README.md"
    (line,) = [x for x in README.splitlines() if x.startswith("| cables float32 | ")]  # whatever its numbers
    assert README.count(line) == 1
    bad.write_text(README.replace(line, line.replace("| cables float32 | ", "| cables float32 | 9.9e9 ", 1)))
    env = {**os.environ, "PYTHONPATH": ROOT}
    run = subprocess.run([sys.executable, SCRIPT, "--check", "--readme", str(bad)], capture_output=True, text=True,
                         env=env, timeout=120)
    assert run.returncode == 1 and "'tension-throughput' differs" in run.stderr
    run = subprocess.run([sys.executable, SCRIPT, "--write", "--readme", str(bad)], capture_output=True, text=True,
                         env=env, timeout=120)
    assert run.returncode == 0 and bad.read_text() == README


@pytest.mark.parametrize("x, text", [(0.0588, "0.059"), (0.5026, "0.50"), (2.657, "2.7"), (30.004, "30"),
                                     (120.01, "120"), (20.14, "20"), (9.6, "9.6")])
def test_sig(x, text):
    assert rt.sig(x) == text


@pytest.mark.parametrize("x, text", [(9612.0, "9.6e3"), (67130.0, "6.7e4"), (1.0e6, "1.0e6"), (5.87e6, "5.9e6")])
def test_sci(x, text):
    assert rt.sci(x) == text
