"""The docs stand alone and their command lines work as written.

Checked here: every page's relative links resolve and nothing points outside the repository;
every command line of README's "Everyday commands" parses as ``hydro`` reads it (its
subcommand, options and choices), and those that finish in seconds run as written in a
scratch directory (``runs/`` there), shortened by ``--duration`` or ``--limit`` where the
command has it; every ``cantools monitor`` line parses as cantools reads it. The long ones
run in the tests of their own: ``hydro launch`` (test_dds, test_container,
test_socketcand_server), ``hydro faults`` (test_faults), ``hydro replay`` (test_dds,
test_view), ``hydro identify`` and ``hydro experiment`` (test_identify); ``hydro arm`` and
``hydro estop`` need a running graph."""

from __future__ import annotations

import argparse
import re
import shlex
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def test_readme_is_short_and_the_docs_pages_exist():
    assert (ROOT / "README.md").stat().st_size < 8 * 1024
    for page in ("theory", "rig-pc", "tuning", "results"):
        assert (ROOT / "docs" / f"{page}.md").is_file(), page


@pytest.mark.parametrize("path", [*DOCS, ROOT / "config" / "rig.yaml"], ids=lambda p: p.name)
def test_nothing_points_outside_the_repository(path):
    text = path.read_text()
    assert not re.search(r"NOTES\.md|DESIGN\.md", text)
    for link in re.findall(r"\]\(([^)#]+)", text):  # relative markdown links resolve
        if "://" not in link:
            assert (path.parent / link).exists(), link


def _monitor_args(line: str) -> argparse.Namespace:
    from cantools.subparsers import monitor

    parser = argparse.ArgumentParser()
    monitor.add_subparser(parser.add_subparsers())
    words = shlex.split(line)
    assert words[:2] == ["cantools", "monitor"]
    return parser.parse_args(words[1:])


def test_the_printed_cantools_monitor_line_parses_as_cantools_reads_it():
    from hydro_bringup.commands.launch import monitor_line

    args = _monitor_args(monitor_line(40123))
    assert args.database == "config/rig.dbc"
    assert args.bus_kwargs == {"host": "127.0.0.1", "port": 40123}


def test_every_cantools_monitor_line_in_the_docs_parses():
    lines = [
        m.group(0).split("#")[0]
        for p in DOCS
        for m in re.finditer(r"cantools monitor [^\n`]*", p.read_text())
    ]
    assert lines
    for line in lines:
        args = _monitor_args(line.replace("PORT", "40123"))
        assert args.database == "config/rig.dbc", line


def _everyday() -> list[list[str]]:
    """README's "Everyday commands", each as the words after ``hydro``."""
    block = (ROOT / "README.md").read_text().split("## Everyday commands")[1].split("\n## ")[0]
    lines = [ln.split("#")[0].strip() for ln in block.splitlines() if ln.strip()]
    cmds = [part.strip() for ln in lines for part in ln.split(" / ") if part.startswith("hydro")]
    return [shlex.split(cmd)[1:] for cmd in cmds if cmd.startswith("hydro ")]


def test_every_everyday_command_parses_as_hydro_reads_it(capsys):
    from hydro_bringup.cli import build_parser

    commands = _everyday()
    assert len(commands) >= 20
    for words in commands:
        try:
            build_parser().parse_args(words)
        except SystemExit:
            pytest.fail(f"hydro {' '.join(words)}: {capsys.readouterr().err}")


#: the everyday commands that finish in seconds, and what shortens them
_QUICK = {
    ("sim", "pendulum"): ["--duration", "2"],
    ("sim", "step"): [],
    ("analyze",): [],
    ("export",): [],
    ("params", "check"): [],
    ("sweep",): ["--limit", "2"],
    ("sweep-report",): [],
}


def test_the_quick_everyday_commands_run_as_written(tmp_path, monkeypatch, capsys):
    from hydro_bringup.cli import main

    (tmp_path / "config").symlink_to(ROOT / "config")
    monkeypatch.chdir(tmp_path)  # runs/ of the README lines lands in the scratch directory
    ran = []
    for words in _everyday():
        key = next((k for k in _QUICK if tuple(words[: len(k)]) == k), None)
        if key is None or "--params" in words:  # the overlay needs identify's output
            continue
        assert main([*words, *_QUICK[key]]) == 0, f"hydro {' '.join(words)}"
        capsys.readouterr()
        ran.append(" ".join(words[:2]))
    assert ran == [
        "sim pendulum", "sim step", "analyze runs/p1/bag", "export runs/p1", "params check",
        "sweep "
        "config/sweeps/robustness.yaml", "sweep-report runs/sw",
    ]  # fmt: skip
    assert (tmp_path / "runs" / "p1-again" / "summary.json").is_file()
    assert (tmp_path / "runs" / "p1-mat" / "p1.mat").is_file()
    assert (tmp_path / "runs" / "sw" / "report" / "report.md").is_file()
