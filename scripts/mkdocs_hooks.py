"""MkDocs hooks of the documentation site (``mkdocs.yml``: ``hooks``).

The command-line reference is generated at build time from the typer app itself: a page that
holds the marker ``<!-- cli-reference -->`` gets, in its place, every command of ``useek`` with
its usage, help text and options. Nothing is copied by hand, so the reference cannot drift from
``useek --help``.
"""

from __future__ import annotations

from typing import Any

MARKER = "<!-- cli-reference -->"


def _cell(text: str) -> str:
    """``text`` made safe for one markdown table cell: one line, pipes and angle brackets escaped."""
    return " ".join(str(text).split()).replace("|", "\\|").replace("<", "&lt;").replace(">", "&gt;")


def _params_table(command: Any, ctx: Any) -> list[str]:
    """A table of ``command``'s arguments and options: spelling with type, and help with the
    default and the range, exactly as ``--help`` words them."""
    rows = []
    for param in command.get_params(ctx):
        if getattr(param, "hidden", False) or param.name in ("help", "install_completion", "show_completion"):
            continue
        record = param.get_help_record(ctx) if param.param_type_name == "option" else None
        if record is None:
            spelling, help_text = ((param.metavar or param.name or "").upper(), getattr(param, "help", "") or "")
            spelling = f"{spelling} (argument)"
        else:
            spelling, help_text = record
        rows.append(f"| `{' '.join(spelling.split())}` | {_cell(help_text)} |")
    if not rows:
        return []
    return ["| option | help |", "|---|---|", *rows, ""]


def command_reference(app: Any, prog: str = "useek") -> str:
    """Markdown of every command of the typer ``app``: one section per command (full path as its
    heading), with its usage line, help text and a table of its arguments and options."""
    import typer

    root = typer.main.get_command(app)
    out: list[str] = []

    def is_group(command: Any) -> bool:  # typer's commands are click's or its vendored copy's: duck-typed
        return hasattr(command, "list_commands") and hasattr(command, "get_command")

    def walk(command: Any, path: list[str], parent: Any) -> None:
        ctx = command.context_class(command, info_name=path[-1], parent=parent)
        name = " ".join(path)
        if path != [prog] or not is_group(command):
            out.extend([f"## `{name}`", ""])
        else:
            out.extend([f"## `{name}` (global options)", ""])
        usage = " ".join(command.collect_usage_pieces(ctx))
        out.extend([f"```\n{name} {usage}\n```", ""])
        if command.help:
            out.extend([command.help.strip(), ""])
        out.extend(_params_table(command, ctx))
        if is_group(command):
            for sub in command.list_commands(ctx):
                child = command.get_command(ctx, sub)
                if child is not None and not child.hidden:
                    walk(child, [*path, sub], ctx)

    walk(root, [prog], None)
    return "\n".join(out).rstrip() + "\n"


def on_page_markdown(markdown: str, page: Any, config: Any, files: Any) -> str:
    """Put the generated command reference where a page holds :data:`MARKER`."""
    if MARKER not in markdown:
        return markdown
    from useek.cli import app

    return markdown.replace(MARKER, command_reference(app))
