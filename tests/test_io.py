"""useek.io: report writing."""

from __future__ import annotations

from useek.io import print_or_write


def test_print_or_write_prints_without_a_path_and_writes_with_one(tmp_path, capsys):
    print_or_write("| a |\n", None)
    assert capsys.readouterr().out == "| a |\n"
    out = tmp_path / "report.md"
    print_or_write("| b |\n", out)
    assert out.read_text() == "| b |\n" and capsys.readouterr().out == f"wrote {out}\n"
    assert [p.name for p in tmp_path.iterdir()] == ["report.md"]  # no temporary file left
