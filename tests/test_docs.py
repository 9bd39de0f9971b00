"""The documentation: the site builds strictly, the README stays a reference, every published table carries
its provenance, and the indexes generated from their sources are current."""

from __future__ import annotations

import os
import re
import subprocess
import sys
import tomllib

import pytest

pytestmark = pytest.mark.unit  # the module's tier: no simulator, no Snakemake run


def test_the_site_builds_strictly(root, tmp_path):
    """`mkdocs build --strict` fails on a broken link, a missing page or snippet, or an API name that does not
    resolve; the built site has the API reference, the configuration reference and the results page."""
    res = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "-d", str(tmp_path / "site")],
        capture_output=True,
        text=True,
        cwd=root,
        env={**os.environ, "NO_MKDOCS_2_WARNING": "1"},
    )
    assert res.returncode == 0, res.stdout[-3000:] + res.stderr[-3000:]
    site = tmp_path / "site"
    assert "make_env" in (site / "reference" / "sim" / "index.html").read_text()
    assert "probes.seeds" in (site / "configuration" / "index.html").read_text()
    assert "Provenance" in (site / "results" / "default" / "index.html").read_text()


def test_the_readme_is_a_reference(root):
    text = (root / "README.md").read_text()
    assert len(text.splitlines()) <= 250
    hashes = [
        h for h in re.findall(r"\b[0-9a-f]{7,40}\b", text) if re.search(r"[a-f]", h) and re.search(r"\d", h)
    ]
    assert not hashes, f"commit hashes in the README: {hashes}"
    headers = [
        line for line in text.splitlines() if line.startswith("| ") and re.search(r"wall|CPU|minutes", line)
    ]
    assert not headers, f"a timing table in the README: {headers}"


def test_every_published_table_carries_its_provenance(root):
    from vlaprobe.reporting.summary import tables_without_provenance

    pages = sorted((root / "docs" / "results").glob("*/index.md"))
    assert pages, "no results page"
    for page in pages:
        text = page.read_text()
        assert text.count("|---") >= 2, page  # it has tables
        assert not tables_without_provenance(text), (page, tables_without_provenance(text))
    assert tables_without_provenance("| a |\n|---|\n| 1 |\n\nno provenance\n") == ["| a |"]


def test_the_changelog_has_the_current_version(root):
    version = tomllib.loads((root / "pyproject.toml").read_text())["project"]["version"]
    from vlaprobe import __version__

    assert version == __version__
    assert f"## [{version}]" in (root / "CHANGELOG.md").read_text()


def test_the_benchmark_index_is_current(root):
    """benchmarks/README.md is what `python benchmarks/harness.py` writes from the scripts and their results."""
    sys.path.insert(0, str(root / "benchmarks"))
    try:
        import harness
    finally:
        sys.path.remove(str(root / "benchmarks"))
    assert (root / "benchmarks" / "README.md").read_text() == harness.index(), (
        "run `python benchmarks/harness.py`"
    )
    for script in harness.benchmarks():
        d = harness.describe(script)
        assert d["question"] and d["reference"] and d["command"].startswith("python benchmarks/"), script.name
        assert "report(" in script.read_text(), f"{script.name} writes no result through the harness"
