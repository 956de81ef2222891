"""The docs stand alone and their command lines work as written."""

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
