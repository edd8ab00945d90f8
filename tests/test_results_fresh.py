"""Every committed result is current: each JSON under results/ was made by this rbmc version (its
"provenance", from rbmc.results.provenance()), or results/ARCHIVAL.toml lists it with a reason.

Figures are judged by the JSON of the same name beside them (or the one [judged_by] names). An
archival entry of kind "valid" names the code it measures and the commit up to which that code was
reviewed; it fails as soon as a later commit touches that code.
"""

from __future__ import annotations

import json
import os
import subprocess
import tomllib

import pytest

import rbmc

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MANIFEST = "results/ARCHIVAL.toml"
NOT_RESULTS = {MANIFEST}  # files under results/ that are not results
KINDS = ("valid", "historical")
MIN_REASON = 60  # characters: a reason says why the file is still valid or what it documents


def result_files(root: str) -> list[str]:
    """Paths (relative to root, '/'-separated) of every file under root/results, sorted."""
    out = []
    for folder, _, names in os.walk(os.path.join(root, "results")):
        for name in names:
            rel = os.path.relpath(os.path.join(folder, name), root).replace(os.sep, "/")
            if rel not in NOT_RESULTS and not name.startswith("."):
                out.append(rel)
    return sorted(out)


def load_manifest(root: str) -> dict:
    path = os.path.join(root, MANIFEST)
    if not os.path.exists(path):
        return {"judged_by": {}, "archival": {}}
    with open(path, "rb") as f:
        data = tomllib.load(f)
    return {"judged_by": data.get("judged_by", {}), "archival": data.get("archival", {})}


def made_by(data) -> tuple[str | None, str | None]:
    """(rbmc version, commit) a results JSON records; older files kept a version under "versions"."""
    if not isinstance(data, dict):
        return None, None
    prov = data.get("provenance")
    if isinstance(prov, dict):
        return prov.get("rbmc"), prov.get("commit")
    legacy = data.get("versions")
    return (legacy.get("rbmc") if isinstance(legacy, dict) else None), None


def json_problem(root: str, rel: str, manifest: dict, version: str) -> str | None:
    """Why the JSON results file rel is not acceptable, or None."""
    try:
        with open(os.path.join(root, rel)) as f:
            data = json.load(f)
    except (OSError, ValueError) as e:
        return f"{rel}: not readable JSON ({e})"
    ver, commit = made_by(data)
    current = ver == version and isinstance(commit, str) and len(commit) >= 7
    listed = rel in manifest["archival"]
    if current and listed:
        return f"{rel}: made by rbmc {version} (commit {commit[:10]}): remove its entry from {MANIFEST}"
    if current or listed:
        return None
    if ver == version:
        return (f"{rel}: made by rbmc {version} but records no git commit: regenerate it from a git checkout "
                f"(or with RBMC_GIT_COMMIT set where the tree has no .git)")
    return (f"{rel}: made by rbmc {ver or '(no version recorded)'}, current is {version}: regenerate it with "
            f"the script under experiments/ that writes it, or list it in {MANIFEST} with a reason")


def judge_of(rel: str, manifest: dict) -> str:
    """The JSON that a non-JSON results file (a figure) is judged by."""
    return manifest["judged_by"].get(rel) or os.path.splitext(rel)[0] + ".json"


def file_problem(root: str, rel: str, manifest: dict, version: str) -> str | None:
    if rel.endswith(".json"):
        return json_problem(root, rel, manifest, version)
    judge = judge_of(rel, manifest)
    if not os.path.exists(os.path.join(root, judge)):
        return (f"{rel}: no {judge} beside it records what made it: write one, or map it to its JSON "
                f"under [judged_by] in {MANIFEST}")
    why = json_problem(root, judge, manifest, version)
    return f"{rel} (judged by {judge}): {why}" if why else None


def entry_problems(root: str, rel: str, entry) -> list[str]:
    """Structural problems of one archival entry (the git review check is separate)."""
    if not isinstance(entry, dict):
        return [f"{MANIFEST} [{rel}]: must be a table with kind and reason"]
    out = []
    if not os.path.exists(os.path.join(root, rel)):
        out.append(f"{MANIFEST} [{rel}]: no such file: remove the entry")
    if not rel.endswith(".json"):
        out.append(f"{MANIFEST} [{rel}]: list the JSON, figures are judged by their JSON")
    if entry.get("kind") not in KINDS:
        out.append(f"{MANIFEST} [{rel}]: kind must be one of {KINDS}, got {entry.get('kind')!r}")
    reason = entry.get("reason")
    if not isinstance(reason, str) or len(" ".join(reason.split())) < MIN_REASON:
        out.append(f"{MANIFEST} [{rel}]: reason must say, in at least {MIN_REASON} characters, why the file "
                   f"is still valid or what it documents historically")
    if entry.get("kind") == "valid":
        code = entry.get("code")
        if not (isinstance(code, list) and code and all(isinstance(c, str) for c in code)):
            out.append(f"{MANIFEST} [{rel}]: a valid entry lists the code it measures in code = [paths]")
        else:
            out += [f"{MANIFEST} [{rel}]: code path {c} does not exist" for c in code
                    if not os.path.exists(os.path.join(root, c))]
        if not isinstance(entry.get("reviewed_to"), str):
            out.append(f"{MANIFEST} [{rel}]: a valid entry names the commit its code was reviewed to (reviewed_to)")
    return out


def _git(root: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", "-C", root, *args], capture_output=True, text=True, timeout=60)


def changed_since(root: str, commit: str, paths: list[str]) -> list[str] | None:
    """One-line logs of the commits after commit that touch paths, or None without that history."""
    if _git(root, "cat-file", "-e", f"{commit}^{{commit}}").returncode != 0:
        return None
    log = _git(root, "log", "--format=%h %s", f"{commit}..HEAD", "--", *paths)
    return log.stdout.splitlines() if log.returncode == 0 else None


def in_git_checkout(root: str) -> bool:
    try:
        top = _git(root, "rev-parse", "--show-toplevel")
    except (OSError, subprocess.SubprocessError):
        return False
    return top.returncode == 0 and os.path.realpath(top.stdout.strip()) == os.path.realpath(root)


# --- the repository's results ------------------------------------------------------------------

MANIFEST_DATA = load_manifest(ROOT)


@pytest.mark.parametrize("rel", result_files(ROOT))
def test_result_is_current_or_archival(rel):
    why = file_problem(ROOT, rel, MANIFEST_DATA, rbmc.__version__)
    assert why is None, why


@pytest.mark.parametrize("rel", sorted(r for r in MANIFEST_DATA["archival"] if r.endswith(".json")))
def test_archival_json_carries_its_manifest_entry(rel):
    # An archival file says itself why it is kept (experiments/mark_archival.py copies the entry in).
    with open(os.path.join(ROOT, rel)) as f:
        data = json.load(f)
    entry = MANIFEST_DATA["archival"][rel]
    want = {k: entry[k] for k in ("kind", "made", "reason", "regenerate") if k in entry}
    assert data.get("archival") == want, f"{rel}: run python experiments/mark_archival.py"


def test_manifest_entries_are_well_formed():
    problems = [p for rel, e in MANIFEST_DATA["archival"].items() for p in entry_problems(ROOT, rel, e)]
    problems += [f"{MANIFEST} [judged_by] {img} -> {js}: no such JSON" for img, js in MANIFEST_DATA["judged_by"].items()
                 if not os.path.exists(os.path.join(ROOT, js))]
    assert not problems, "\n".join(problems)


@pytest.mark.parametrize("rel", sorted(r for r, e in MANIFEST_DATA["archival"].items()
                                       if isinstance(e, dict) and e.get("kind") == "valid"))
def test_valid_archival_code_unchanged_since_review(rel):
    entry = MANIFEST_DATA["archival"][rel]
    if not in_git_checkout(ROOT):
        pytest.skip("not a git checkout: cannot see which commits touched the measured code")
    changes = changed_since(ROOT, entry["reviewed_to"], entry["code"])
    if changes is None:
        pytest.skip(f"commit {entry['reviewed_to'][:10]} is not in this clone's history (shallow clone?)")
    assert not changes, (
        f"{rel} is archival as 'valid' because {', '.join(entry['code'])} did not change since "
        f"{entry['reviewed_to'][:10]}, but these commits touched it:\n  " + "\n  ".join(changes)
        + f"\nregenerate it ({entry.get('regenerate', 'its script under experiments/')}) and drop the entry, "
        f"or review the change, say why in its reason and move reviewed_to in {MANIFEST}")


# --- the mechanism, on small trees ---------------------------------------------------------------

def _tree(tmp_path, files: dict, manifest: str = "") -> str:
    for rel, content in files.items():
        path = tmp_path / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_bytes(content) if isinstance(content, bytes) else path.write_text(json.dumps(content))
    if manifest:
        (tmp_path / MANIFEST).write_text(manifest)
    return str(tmp_path)


def _problems(root: str, version: str = "9.9.0") -> list[str]:
    m = load_manifest(root)
    return [p for rel in result_files(root) if (p := file_problem(root, rel, m, version))]


FRESH = {"provenance": {"rbmc": "9.9.0", "commit": "0123456789abcdef0123456789abcdef01234567"}}
REASON = "documents the previous planner's throughput, the baseline the README compares against"


def test_mechanism_accepts_current_files_and_their_figures(tmp_path):
    root = _tree(tmp_path, {"results/bench/a.json": FRESH, "results/paper/f.json": FRESH,
                            "results/paper/f.png": b"\x89PNG"})
    assert _problems(root) == []


def test_mechanism_rejects_older_unstamped_and_commitless_files(tmp_path):
    root = _tree(tmp_path, {
        "results/old.json": {"provenance": {"rbmc": "9.8.0", "commit": "0123456789"}},
        "results/legacy.json": {"versions": {"rbmc": "0.1.0"}},
        "results/none.json": {"rows": []},
        "results/list.json": [1, 2],
        "results/nocommit.json": {"provenance": {"rbmc": "9.9.0", "commit": None}},
        "results/broken.json": b"{not json",
    })
    problems = _problems(root)
    assert len(problems) == 6, problems
    text = "\n".join(problems)
    assert "results/old.json: made by rbmc 9.8.0" in text
    assert "results/legacy.json: made by rbmc 0.1.0" in text
    assert "results/none.json: made by rbmc (no version recorded)" in text
    assert "nocommit.json: made by rbmc 9.9.0 but records no git commit" in text


def test_mechanism_judges_figures_by_their_json(tmp_path):
    root = _tree(tmp_path, {"results/p/old.json": {"versions": {"rbmc": "0.1.0"}}, "results/p/old.png": b"x",
                            "results/p/orphan.png": b"x", "results/p/shot.png": b"x", "results/p/run.json": FRESH},
                 '[judged_by]\n"results/p/shot.png" = "results/p/run.json"\n')
    problems = _problems(root)
    assert sorted(p.split(":")[0] for p in problems) == [
        "results/p/old.json", "results/p/old.png (judged by results/p/old.json)", "results/p/orphan.png"]


def test_mechanism_archival_entries_need_a_reason_and_go_stale(tmp_path):
    manifest = (f'[archival."results/kept.json"]\nkind = "historical"\nreason = "{REASON}"\n'
                f'[archival."results/fresh.json"]\nkind = "historical"\nreason = "{REASON}"\n'
                '[archival."results/lazy.json"]\nkind = "valid"\nreason = "still fine"\n'
                f'[archival."results/gone.json"]\nkind = "someday"\nreason = "{REASON}"\n')
    root = _tree(tmp_path, {"results/kept.json": {"rows": []}, "results/fresh.json": FRESH,
                            "results/lazy.json": {"rows": []}}, manifest)
    problems = _problems(root)
    assert problems == [f"results/fresh.json: made by rbmc 9.9.0 (commit 0123456789): remove its entry from {MANIFEST}"]
    m = load_manifest(root)
    structural = {rel: entry_problems(root, rel, e) for rel, e in m["archival"].items()}
    assert structural["results/kept.json"] == [] and structural["results/fresh.json"] == []
    assert any("reason must say" in p for p in structural["results/lazy.json"])
    assert any("code = [paths]" in p for p in structural["results/lazy.json"])
    assert any("reviewed_to" in p for p in structural["results/lazy.json"])
    assert any("no such file" in p for p in structural["results/gone.json"])
    assert any("kind must be one of" in p for p in structural["results/gone.json"])


def test_mechanism_sees_commits_after_the_review(tmp_path):
    root = str(tmp_path)
    env = {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t",
           "GIT_COMMITTER_EMAIL": "t@t"}

    def git(*args):
        return subprocess.run(["git", "-C", root, *args], check=True, capture_output=True, text=True, env=env).stdout

    git("init", "-q")
    (tmp_path / "code").mkdir()
    (tmp_path / "code" / "a.py").write_text("x = 1\n")
    (tmp_path / "other.py").write_text("y = 1\n")
    git("add", "-A")
    git("commit", "-qm", "first")
    reviewed = git("rev-parse", "HEAD").strip()
    (tmp_path / "other.py").write_text("y = 2\n")
    git("commit", "-qam", "unrelated change")
    assert in_git_checkout(root)
    assert changed_since(root, reviewed, ["code"]) == []
    (tmp_path / "code" / "a.py").write_text("x = 2\n")
    git("commit", "-qam", "change the measured code")
    changes = changed_since(root, reviewed, ["code"])
    assert len(changes) == 1 and changes[0].endswith("change the measured code")
    assert changed_since(root, "f" * 40, ["code"]) is None


# --- rbmc.results.provenance ---------------------------------------------------------------------

def _git_env():
    return {**os.environ, "GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t",
            "GIT_COMMITTER_EMAIL": "t@t"}


def test_provenance_names_this_version_and_checkout():
    from rbmc.results.provenance import provenance

    p = provenance()
    assert p["rbmc"] == rbmc.__version__
    assert set(p) >= {"rbmc", "commit", "dirty", "python", "jax", "machine", "load_average", "devices"}
    assert p["machine"]["cpu_count"] == os.cpu_count() and p["devices"] and p["devices"][0]["platform"]
    pkg_root = os.path.dirname(os.path.dirname(os.path.abspath(rbmc.__file__)))
    if in_git_checkout(pkg_root):
        assert p["commit"] == _git(pkg_root, "rev-parse", "HEAD").stdout.strip()
        assert isinstance(p["dirty"], bool)


def test_provenance_commit_and_dirty_of_the_package_tree(tmp_path, monkeypatch):
    import importlib

    pm = importlib.import_module("rbmc.results.provenance")  # rbmc.results.provenance is the function

    env = _git_env()

    def git(*args):
        return subprocess.run(["git", "-C", str(tmp_path), *args], check=True, capture_output=True, text=True,
                              env=env).stdout.strip()

    (tmp_path / "rbmc").mkdir()
    (tmp_path / "rbmc" / "__init__.py").write_text("")
    (tmp_path / "results").mkdir()
    (tmp_path / "results" / "r.json").write_text("{}")
    git("init", "-q")
    git("add", "-A")
    git("commit", "-qm", "c")
    monkeypatch.setattr(rbmc, "__file__", str(tmp_path / "rbmc" / "__init__.py"))
    monkeypatch.delenv(pm.COMMIT_ENV, raising=False)
    assert pm.source_commit() == (git("rev-parse", "HEAD"), False)
    (tmp_path / "results" / "r.json").write_text('{"a": 1}')  # a rewritten result is not a source change
    (tmp_path / "untracked.py").write_text("")
    assert pm.source_commit()[1] is False
    (tmp_path / "rbmc" / "__init__.py").write_text("x = 1\n")
    assert pm.source_commit()[1] is True

    # a package that is not the top of a checkout (a copied tree, or site-packages inside some repo)
    inner = tmp_path / "site" / "rbmc"
    inner.mkdir(parents=True)
    monkeypatch.setattr(rbmc, "__file__", str(inner / "__init__.py"))
    assert pm.source_commit() == (None, None)
    monkeypatch.setenv(pm.COMMIT_ENV, "abc1234")
    monkeypatch.setenv(pm.DIRTY_ENV, "1")
    assert pm.source_commit() == ("abc1234", True)

    # the runner's statement wins over a .git that holds another commit (a GPU host's copied tree)
    monkeypatch.setattr(rbmc, "__file__", str(tmp_path / "rbmc" / "__init__.py"))
    monkeypatch.setenv(pm.DIRTY_ENV, "0")
    assert pm.source_commit() == ("abc1234", False)
    monkeypatch.delenv(pm.COMMIT_ENV)
    assert pm.source_commit() == (git("rev-parse", "HEAD"), True)
