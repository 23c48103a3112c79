"""The documentation site builds strictly (a broken link, a missing page or an unresolved API
reference fails), offline, and its command-line reference is generated from the program."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from repo_scripts import load_repo_script

ROOT = Path(__file__).resolve().parents[1]


def test_the_cli_reference_holds_every_command():
    import typer

    from useek.cli import app

    hooks = load_repo_script("scripts/mkdocs_hooks.py")
    text = hooks.command_reference(app)
    root = typer.main.get_command(app)
    ctx = root.context_class(root, info_name="useek")
    for name in root.list_commands(ctx):
        assert f"## `useek {name}`" in text
    for line in ("## `useek sim evaluate`", "## `useek place`", "`--open-loop`", "`--version`"):
        assert line in text
    page = "# CLI\n\n" + hooks.MARKER + "\n"
    assert hooks.on_page_markdown(page, None, None, None).startswith("# CLI\n\n## `useek` (global options)")
    assert hooks.on_page_markdown("no marker", None, None, None) == "no marker"


@pytest.mark.slow
def test_the_docs_build_strictly(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings_handlers.python")
    env = {**os.environ, "NO_MKDOCS_2_WARNING": "1"}
    done = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(tmp_path / "site")],
        cwd=ROOT, capture_output=True, text=True, env=env, timeout=300,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    built = tmp_path / "site"
    assert (built / "reference" / "cli" / "index.html").is_file()
    assert 'id="useek.perception.scene_to_cloud"' in (built / "reference" / "api" / "perception" / "index.html").read_text()
