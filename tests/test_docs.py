"""The README's and the docs pages' result tables are verbatim copies of the committed reports
they cite; the README stays short."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from repo_scripts import load_repo_script

ROOT = Path(__file__).resolve().parents[1]


def _tables_module():
    return load_repo_script("scripts/readme_tables.py")


def test_readme_result_tables_match_their_reports():
    tables = _tables_module()
    readme = (ROOT / "README.md").read_text()
    assert tables.BLOCK.search(readme), "README.md has no results block"
    assert tables.stale_blocks(readme) == [], "run `python scripts/readme_tables.py` after regenerating a report"


def test_docs_pages_result_tables_match_their_reports():
    tables = _tables_module()
    pages = tables.pages_with_blocks()
    assert ROOT / "README.md" in pages and len(pages) > 3, "the findings pages hold their tables as results blocks"
    stale = {p.relative_to(ROOT).as_posix(): tables.stale_blocks(p.read_text()) for p in pages}
    assert {p: s for p, s in stale.items() if s} == {}, "run `python scripts/readme_tables.py` after regenerating a report"


def test_the_readme_is_short():
    """At most 200 lines, and no line of prose over 400 characters (tables and code are not prose)."""
    lines = (ROOT / "README.md").read_text().splitlines()
    assert len(lines) <= 200, f"README.md has {len(lines)} lines: move findings to docs/findings/"
    in_code = False
    long_prose = []
    for number, line in enumerate(lines, 1):
        if line.startswith("```"):
            in_code = not in_code
        elif not in_code and not line.startswith("|") and len(line) > 400:
            long_prose.append(number)
    assert long_prose == [], f"prose lines over 400 characters: {long_prose}"


def test_the_checker_sees_a_changed_number(tmp_path):
    tables = _tables_module()
    report = tmp_path / "docs" / "table.md"
    report.parent.mkdir()
    report.write_text("# Report\n\nCommand: `x`\n\n| a | b |\n|---|---|\n| 1 | 0.42 |\n\nfooter\n")
    readme = "intro\n<!-- results: docs/table.md -->\nold\n<!-- /results -->\nend\n"
    assert tables.stale_blocks(readme, tmp_path) == ["docs/table.md"]
    synced = tables.render(readme, tmp_path)
    assert synced == "intro\n<!-- results: docs/table.md -->\n| a | b |\n|---|---|\n| 1 | 0.42 |\n<!-- /results -->\nend\n"
    assert tables.stale_blocks(synced, tmp_path) == []
    assert tables.stale_blocks(synced.replace("0.42", "0.43"), tmp_path) == ["docs/table.md"]
    (tmp_path / "docs" / "empty.md").write_text("no table here\n")
    with pytest.raises(ValueError, match="no markdown table"):
        tables.first_table(tmp_path / "docs" / "empty.md")


def test_a_block_can_copy_the_table_of_one_section(tmp_path):
    tables = _tables_module()
    report = tmp_path / "docs" / "robust.md"
    report.parent.mkdir()
    report.write_text(
        "# Robustness\n\n| intro | x |\n|---|---|\n| a | 1 |\n\n## noise (std)\n\n| m | level | knife |\n|---|---|---|\n| useek | 0.0 | 83.7 |\n\n"
        "![noise](noise.png)\n\n## table (table points / object points)\n\n| m | level | knife |\n|---|---|---|\n| useek | 0.25 | 5.9 |\n"
    )
    readme = 'x\n<!-- results: docs/robust.md section="table" -->\n<!-- /results -->\ny\n<!-- results: docs/robust.md -->\n<!-- /results -->\n'
    synced = tables.render(readme, tmp_path)
    assert "| useek | 0.25 | 5.9 |\n<!-- /results -->" in synced and "| a | 1 |\n<!-- /results -->" in synced
    assert "83.7" not in synced
    assert tables.render(synced, tmp_path) == synced  # idempotent
    assert tables.stale_blocks(synced, tmp_path) == []
    assert tables.stale_blocks(synced.replace("| 5.9 |", "| 6.0 |"), tmp_path) == ["docs/robust.md (table)"]
    assert tables.stale_blocks(synced.replace("| a | 1 |", "| a | 2 |"), tmp_path) == ["docs/robust.md"]
    with pytest.raises(ValueError, match="0 headings titled 'slab'"):
        tables.first_table(report, "slab")
    (tmp_path / "docs" / "bare.md").write_text("## noise\n\ntext only\n## table\n| a |\n")
    with pytest.raises(ValueError, match="no markdown table under 'noise'"):
        tables.first_table(tmp_path / "docs" / "bare.md", "noise")


def test_every_readme_block_fails_the_check_when_a_cell_changes():
    """Negative control on the real README and pages: change one number in each results block,
    and the checker names exactly that block."""
    tables = _tables_module()
    readme = (ROOT / "README.md").read_text()
    assert {tables._name(m) for m in tables.BLOCK.finditer(readme)} >= {"docs/results/manipulation/table.md", "docs/results/keypoints/table.md"}
    robustness = (ROOT / "docs" / "findings" / "robustness.md").read_text()
    assert "docs/results/robustness/table.md (table)" in {tables._name(m) for m in tables.BLOCK.finditer(robustness)}
    for page in tables.pages_with_blocks():
        _each_block_fails_when_changed(tables, page.read_text())


def _each_block_fails_when_changed(tables, readme: str) -> None:
    blocks = list(tables.BLOCK.finditer(readme))
    names = [tables._name(m) for m in blocks]
    for m, name in zip(blocks, names):
        body = m.group("body")
        last_row = body.splitlines()[-1]
        cells = last_row.split("|")
        cells[-2] = cells[-2] + "0"  # one cell of the last row changed
        broken = readme[: m.start("body")] + body.replace(last_row, "|".join(cells)) + readme[m.end("body") :]
        assert tables.stale_blocks(broken) == [name]


def test_the_scanned_mug_report_is_written_from_its_episodes():
    """benchmarks/scanned_mugs.py counts placements per scanned object from the episode records
    and writes its table from results.json alone."""
    module = load_repo_script("benchmarks/scanned_mugs.py")
    records = [{"instance": name, "overall_success": ok} for name, ok in [("mug", True), ("blue_cup", False), ("mug", False), ("blue_cup", True), ("mug", True)]]
    assert module.per_object(records) == {"mug": [2, 3], "blue_cup": [1, 2]}
    summary = {"grasp_success": 0.8, "overall_success": 0.6, "failures": {"none": 3, "ik": 2}}
    results = {"command": "python benchmarks/scanned_mugs.py", "code_version": "abc", "episodes": 5, "seed": 0,
               "rows": [{"scale": 1.0, "method": "oracle", "summary": summary, "objects": module.per_object(records)}]}
    table = module.scanned_table(results)
    assert "| scale | method | grasp | overall | blue_cup | mug | failures |" in table
    assert "| 1.0 | oracle | 0.80 | 0.60 | 1/2 | 2/3 | ik 2 |" in table


def test_the_pick_offset_report_splits_episodes_by_outcome(tmp_path):
    """benchmarks/pick_offsets.py reads a report's episodes and counts flipped grasps per outcome;
    a report written before pick offsets is refused."""
    module = load_repo_script("benchmarks/pick_offsets.py")
    folder = tmp_path / "report" / "knife" / "ndf"
    folder.mkdir(parents=True)
    records = [
        {"episode": 0, "grasp_success": True, "failure": "placed off target", "pick_offset_m": 0.01, "pick_offset_rad": 0.1, "place_offset_m": 0.02, "place_offset_rad": 1.5},
        {"episode": 1, "grasp_success": False, "failure": "ik (handle nominal: ik)", "pick_offset_m": 0.02, "pick_offset_rad": 3.0},
        {"episode": 2, "grasp_success": False, "failure": "ik (handle nominal: ik)", "pick_offset_m": 0.04, "pick_offset_rad": 0.2},
        {"episode": 3, "grasp_success": False, "failure": "grasp", "pick_offset_m": 0.05, "pick_offset_rad": 2.0},
        {"episode": 4, "grasp_success": False, "failure": "infeasible (k: no pose)", "pick_offset_m": None, "pick_offset_rad": None},
    ]
    (folder / "episodes.jsonl").write_text("\n".join(json.dumps(r) for r in records))
    rows = {r["outcome"]: r for r in module.offset_rows(tmp_path / "report")}
    assert set(rows) == {"grasped", "ik", "other"}
    assert rows["ik"]["episodes"] == 2 and rows["ik"]["flipped"] == 1 and rows["ik"]["median_mm"] == pytest.approx(30.0)
    assert rows["other"]["flipped"] == 1 and rows["grasped"]["flipped"] == 0
    assert (rows["grasped"]["places"], rows["grasped"]["place_rad"], rows["ik"]["places"], rows["ik"]["place_rad"]) == (1, 1.5, 0, None)
    for r in records:
        r.pop("pick_offset_rad")
    (folder / "episodes.jsonl").write_text("\n".join(json.dumps(r) for r in records))
    with pytest.raises(ValueError, match="no episode has a pick offset"):
        module.offset_rows(tmp_path / "report")


def test_committed_reports_record_no_absolute_paths():
    module = load_repo_script("scripts/portable_reports.py")
    files = module.report_files(ROOT / "docs" / "results")
    assert files, "no reports found"
    bad = {str(f.relative_to(ROOT)): module.absolute_paths(f)[:3] for f in files if module.absolute_paths(f)}
    assert bad == {}, "run `python scripts/portable_reports.py`"


def test_commands_are_recorded_with_portable_paths(tmp_path):
    from useek.provenance import portable_command, portable_path, portable_text

    root = tmp_path / "repo"
    argv = ["benchmark", "--data", str(tmp_path / "shared" / "data"), "--out", str(root / "docs" / "r"), "--url", "https://x.org/a/b", "runs/rel"]
    assert portable_command(argv, root) == "benchmark --data ../shared/data --out docs/r --url https://x.org/a/b runs/rel"
    assert portable_path("runs/rel", root) == "runs/rel"
    assert portable_text("grasp / overall 0.5/0.4 at /abs/x", Path("/abs")) == "grasp / overall 0.5/0.4 at x"


def test_a_recorded_path_is_usable_from_another_working_directory(tmp_path, monkeypatch):
    from useek.provenance import portable_path, recorded_path

    root = tmp_path / "repo"
    (root / "data" / "procedural").mkdir(parents=True)
    recorded = portable_path(root / "data" / "procedural", root)
    assert recorded == "data/procedural"
    monkeypatch.chdir(tmp_path)  # "data/procedural" does not exist from here
    assert recorded_path(recorded, root) == root / "data" / "procedural"
    monkeypatch.chdir(root)
    assert recorded_path(recorded, root) == Path("data/procedural")
    assert recorded_path("/abs/x", root) == Path("/abs/x")


def _archived(results: Path) -> set[str]:
    """Folders that docs/results/ARCHIVED.md lists (lines ``- `path/`: why``), relative to ``results``."""
    import re

    text = (results / "ARCHIVED.md").read_text() if (results / "ARCHIVED.md").is_file() else ""
    return {m.group(1).rstrip("/") for m in re.finditer(r"^- `([^`]+)`", text, re.M)}


def unprovenanced_reports(results: Path) -> list[str]:
    """JSON files under ``results``, not archived, that record no command and code version
    themselves and whose report does not either (the nearest ``results.json`` in their folder or
    above: a per-category ``summary.json`` is part of its report)."""
    import json

    def recorded(path: Path) -> bool:
        try:
            data = json.loads(path.read_text())
        except ValueError:
            return False
        return isinstance(data, dict) and bool(data.get("command")) and bool(data.get("code_version"))

    archived = _archived(results)
    bad = []
    for path in sorted(results.rglob("*.json")):
        rel = path.relative_to(results)
        if any(rel.as_posix() == a or rel.as_posix().startswith(a + "/") for a in archived):
            continue
        owners = [p / "results.json" for p in [path.parent, *path.parent.parents] if p == results or results in p.parents]
        owner = next((o for o in owners if o.is_file()), None)
        if recorded(path) or (owner is not None and recorded(owner)):
            continue
        bad.append(rel.as_posix())
    return bad


def dirty_reports(results: Path) -> list[str]:
    """JSON files under ``results``, not archived, whose recorded code version is a dirty working
    tree (``...-dirty``): made by code that no commit holds, so their command does not reproduce
    them."""
    import json

    archived = _archived(results)
    bad = []
    for path in sorted(results.rglob("*.json")):
        rel = path.relative_to(results).as_posix()
        if any(rel == a or rel.startswith(a + "/") for a in archived):
            continue
        try:
            data = json.loads(path.read_text())
        except ValueError:
            continue
        if isinstance(data, dict) and str(data.get("code_version", "")).endswith("-dirty"):
            bad.append(rel)
    return bad


def test_no_committed_report_was_made_by_a_dirty_tree():
    assert dirty_reports(ROOT / "docs" / "results") == [], "regenerate these from a committed tree (e.g. a git worktree at HEAD)"


def test_the_dirty_check_sees_a_dirty_version(tmp_path):
    import json

    (tmp_path / "a").mkdir()
    (tmp_path / "a" / "results.json").write_text(json.dumps({"command": "useek x", "code_version": "abc1234-dirty"}))
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "results.json").write_text(json.dumps({"command": "useek y", "code_version": "abc1234"}))
    assert dirty_reports(tmp_path) == ["a/results.json"]
    (tmp_path / "ARCHIVED.md").write_text("# Archived\n\n- `a/`: made before reports were regenerated from commits\n")
    assert dirty_reports(tmp_path) == []


def test_every_committed_report_records_its_command_and_code_version():
    results = ROOT / "docs" / "results"
    assert unprovenanced_reports(results) == [], "regenerate these with their command, or list them in docs/results/ARCHIVED.md"
    for folder in _archived(results):
        assert (results / folder).exists(), f"ARCHIVED.md lists {folder}, which does not exist"


def test_the_provenance_check_sees_a_report_without_its_code_version(tmp_path):
    import json

    (tmp_path / "a" / "cat").mkdir(parents=True)
    (tmp_path / "a" / "results.json").write_text(json.dumps({"command": "useek x", "code_version": "abc"}))
    (tmp_path / "a" / "cat" / "summary.json").write_text("{}")  # a part of report a
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "results.json").write_text(json.dumps({"command": "useek y"}))
    (tmp_path / "a" / "old").mkdir()
    (tmp_path / "a" / "old" / "results.json").write_text(json.dumps({"command": "useek z"}))  # its own report, not a's
    (tmp_path / "c.json").write_text("[1, 2]")
    assert unprovenanced_reports(tmp_path) == ["a/old/results.json", "b/results.json", "c.json"]
    (tmp_path / "ARCHIVED.md").write_text("# Archived\n\n- `b/`: made by an older simulator\n")
    assert unprovenanced_reports(tmp_path) == ["a/old/results.json", "c.json"]


def test_the_shipped_models_table_is_the_zoo():
    """docs/results/shipped_models is rendered from the models' own config and metrics: a
    re-shipped model with a stale table fails here."""
    import json

    module = load_repo_script("scripts/shipped_models_table.py")
    report = ROOT / "docs" / "results" / "shipped_models"
    committed = json.loads((report / "results.json").read_text())
    assert committed["rows"] == module.model_rows(), "run `python scripts/shipped_models_table.py`"
    assert module.table_markdown(committed) == (report / "table.md").read_text()
    changed = [dict(r) for r in committed["rows"]]
    changed[0]["miou"] += 0.01
    assert module.table_markdown({**committed, "rows": changed}) != (report / "table.md").read_text()


def test_committed_file_reads_a_file_as_committed_and_refuses_a_missing_one():
    import subprocess

    from useek.provenance import REPO_ROOT, committed_file

    if not (REPO_ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=REPO_ROOT, capture_output=True, text=True, check=True).stdout.strip()
    expected = subprocess.run(["git", "cat-file", "blob", f"{head}:pyproject.toml"], cwd=REPO_ROOT, capture_output=True, check=True).stdout
    assert expected and committed_file(head, "pyproject.toml") == expected
    with pytest.raises(subprocess.CalledProcessError):
        committed_file(head, "no/such/file.txt")


def test_no_machine_path_in_the_code_benchmarks_or_model_cards():
    """Commands and defaults name paths relative to the repository or the data root, never one
    machine's absolute folders (provenance.py documents the rewriting of such paths)."""
    import re

    pattern = re.compile(r"(?<![\w.])/(work|root|home/\w+|tmp|mnt|Users)/")
    files = [*ROOT.glob("benchmarks/*.py"), *ROOT.glob("src/useek/**/*.py"), *ROOT.glob("src/useek/models_zoo/**/*.md"), *ROOT.glob("src/useek/**/*.yaml")]
    hits = [f"{f.relative_to(ROOT)}:{i}" for f in files if f.name != "provenance.py" for i, line in enumerate(f.read_text().splitlines(), 1) if pattern.search(line)]
    assert len(files) > 100 and hits == []


def test_rewritten_reports_do_not_make_the_code_dirty(tmp_path):
    """A benchmark rewrites its committed report while it runs: that must not mark the code that
    runs it as dirty, but a changed source file must."""
    import subprocess

    from useek.provenance import code_version

    def git(*args: str) -> None:
        subprocess.run(["git", "-c", "user.name=t", "-c", "user.email=t@t", *args], cwd=tmp_path, check=True, capture_output=True)

    (tmp_path / "docs" / "results").mkdir(parents=True)
    (tmp_path / "src").mkdir()
    (tmp_path / "docs" / "results" / "r.json").write_text("{}")
    (tmp_path / "src" / "a.py").write_text("x = 1\n")
    git("init", "-q")
    git("add", ".")
    git("commit", "-qm", "first")
    clean = code_version(tmp_path)
    assert clean and not clean.endswith("-dirty") and clean != "unknown"
    (tmp_path / "docs" / "results" / "r.json").write_text('{"a": 1}')
    assert code_version(tmp_path) == clean
    (tmp_path / "src" / "a.py").write_text("x = 2\n")
    assert code_version(tmp_path) == clean + "-dirty"
