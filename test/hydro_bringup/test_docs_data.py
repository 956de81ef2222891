"""The docs' figures come from docs/data: every block with published data is what its data
renders, and a figure edited by hand is found."""

from __future__ import annotations

import re
import shutil

from hydro_bringup.docs_data import check, render_text

from ..conftest import REPO

#: blocks whose data is published (docs/data/*.json); the rest are named as missing
PUBLISHED = {
    "README.md: readme.glance",
    "docs/safety.md: faults.table",
    "docs/results.md: identify.table",
    "docs/results.md: results.comparison",
    "docs/robustness.md: robustness.servos",
    "docs/robustness.md: robustness.thirds",
    "docs/robustness.md: batch.bench",
    "docs/robustness.md: sensitivity.balanced",
    "docs/robustness.md: tune.table",
}


def test_every_block_with_published_data_is_what_its_data_renders():
    missing: list[str] = []
    assert check(REPO, missing) == []
    lacking = {": ".join(line.split(": ")[:2]) for line in missing}
    assert not PUBLISHED & lacking  # those were checked, not skipped
    for line in missing:
        assert "nothing published" in line, line


def test_a_figure_edited_by_hand_is_found(tmp_path):
    for part in ("README.md", "docs"):
        src = REPO / part
        (shutil.copytree if src.is_dir() else shutil.copy)(src, tmp_path / part)
    page = tmp_path / "docs" / "safety.md"
    text = page.read_text()
    block = re.search(r"<!-- data: faults.table -->\n(.*?)<!-- /data -->", text, re.S)
    assert block and "| yes |" in block.group(1)
    body = block.group(1)
    one_more = lambda m: f"| {int(m[1]) + 1} | {m[2]} |"  # noqa: E731
    edited = re.sub(r"\| (\d+) \| (\d+) \|", one_more, body, count=1)
    assert edited != body
    page.write_text(text.replace(body, edited))
    assert check(tmp_path) == ["docs/safety.md: faults.table"]
    # rendering puts it back
    page.write_text(render_text(page.read_text(), tmp_path))
    assert check(tmp_path) == []


def test_a_readme_figure_edited_by_hand_is_found(tmp_path):
    for part in ("README.md", "docs"):
        src = REPO / part
        (shutil.copytree if src.is_dir() else shutil.copy)(src, tmp_path / part)
    readme = tmp_path / "README.md"
    text = readme.read_text()
    glance = re.search(r"<!-- data: readme.glance -->\n(.*?)<!-- /data -->", text, re.S)
    assert glance and re.search(r"\d+ of \d+ injected faults", glance.group(1))
    edited = re.sub(r"(\d+) of (\d+) injected", lambda m: f"{int(m[1]) - 1} of {m[2]} injected",
                    glance.group(1), count=1)  # fmt: skip
    readme.write_text(text.replace(glance.group(1), edited))
    assert check(tmp_path) == ["README.md: readme.glance"]
