"""The documentation: README.md stays a front door, and the mkdocs site in docs/ builds with no warning.

`mkdocs build --strict` (mkdocs.yml: every page in the nav, every link and anchor resolved inside the site)
runs as a process of the venv's mkdocs, so it is not a `fast` test; the README checks read files only.
"""
from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parent.parent
README = REPO / "README.md"
README_MAX_LINES = 220
# [text](target) and ![alt](target); the target ends at whitespace or ')' (an optional "title" follows)
LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
EXTERNAL = re.compile(r"^[a-z][a-z0-9+.-]*:", re.IGNORECASE)      # http:, https:, mailto:, ...


def _relative_links(text: str) -> list[str]:
    """Every link target that names a file of the repository (no scheme, not a bare #anchor)."""
    return [t for t in LINK.findall(text) if not EXTERNAL.match(t) and not t.startswith("#")]


def test_mkdocs_builds_the_site_with_no_warning(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "mkdocs", "build", "--strict", "--config-file",
                           str(REPO / "mkdocs.yml"), "--site-dir", str(tmp_path / "site")],
                          cwd=REPO, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert (tmp_path / "site" / "index.html").is_file()


@pytest.mark.fast
def test_the_readme_is_a_front_door():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= README_MAX_LINES, f"README.md has {len(lines)} lines (at most {README_MAX_LINES})"


@pytest.mark.fast
def test_every_relative_link_in_the_readme_points_to_a_file_that_exists():
    targets = _relative_links(README.read_text(encoding="utf-8"))
    assert targets, "no relative links found: the pattern no longer matches the README's links"
    missing = [t for t in targets if not (REPO / t.split("#", 1)[0]).exists() or t.startswith("/")]
    assert missing == [], f"README.md links to what does not exist: {missing}"


@pytest.mark.fast
def test_the_link_pattern_finds_relative_links_and_leaves_the_others():
    text = ('[a](docs/a.md) [b](docs/b.md#part) ![c](docs/c.png "title") [d](https://example.org/x) '
            '[e](#here) [f](mailto:someone@example.org)')
    assert _relative_links(text) == ["docs/a.md", "docs/b.md#part", "docs/c.png"]
