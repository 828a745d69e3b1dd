"""Every image that README.md or a Markdown file under docs/ shows is in the repository:
the file exists, git tracks it, and .gitignore does not exclude it (a fresh clone would
otherwise show a broken image)."""

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: ![alt](target "title") and <img src="target">
_LINK = re.compile(r"!\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
_IMG = re.compile(r"<img\b[^>]*\bsrc=[\"']([^\"']+)[\"']", re.IGNORECASE)


def _markdown_files():
    return [ROOT / "README.md"] + sorted((ROOT / "docs").rglob("*.md"))


def _images():
    out = []
    for md in _markdown_files():
        text = md.read_text(encoding="utf-8")
        for target in _LINK.findall(text) + _IMG.findall(text):
            if re.match(r"^[a-z]+://", target) or target.startswith("#"):
                continue  # a web address or an anchor: not a file of the repository
            path = (md.parent / target.split("#")[0]).resolve()
            out.append((md.relative_to(ROOT).as_posix(), target, path))
    return out


def _git(*args):
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)


@pytest.fixture(scope="module")
def tracked():
    if shutil.which("git") is None or _git("rev-parse", "--git-dir").returncode != 0:
        pytest.skip("not a git checkout")
    return set(_git("ls-files", "-z").stdout.split("\0"))


def test_markdown_shows_images():
    # the README shows the reproduction figures and docs/reproduce/report.md all of them
    docs = {md for md, _, _ in _images()}
    assert {"README.md", "docs/reproduce/report.md"} <= docs


def test_every_linked_image_exists_and_is_committed(tracked):
    missing, untracked, ignored = [], [], []
    for md, target, path in _images():
        if not path.is_file():
            missing.append((md, target))
            continue
        rel = path.relative_to(ROOT).as_posix()
        if rel not in tracked:
            untracked.append((md, rel))
        # --no-index: the patterns alone, whether or not git already tracks the file
        if _git("check-ignore", "-q", "--no-index", rel).returncode == 0:
            ignored.append((md, rel))
    assert not missing, f"linked images that do not exist: {missing}"
    assert not untracked, f"linked images git does not track: {untracked}"
    assert not ignored, f"linked images .gitignore excludes: {ignored}"
