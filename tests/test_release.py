"""The release's files: the notebook stays output-free in git, every page is on the
site, the changelog has an entry for the package's version."""

from __future__ import annotations

import json
import re
from pathlib import Path

import yaml

from soapy_pwfs._version import __version__

ROOT = Path(__file__).resolve().parents[1]


def _mkdocs() -> dict:
    """mkdocs.yml, its ``!!python/...`` tags read as None (they name Python objects)."""

    class Loader(yaml.SafeLoader):
        pass

    Loader.add_multi_constructor("tag:yaml.org,2002:python/", lambda loader, suffix, node: None)
    return yaml.load((ROOT / "mkdocs.yml").read_text(), Loader=Loader)


def _nav_files(nav) -> list[str]:
    if isinstance(nav, str):
        return [nav]
    if isinstance(nav, dict):
        return [f for v in nav.values() for f in _nav_files(v)]
    return [f for item in nav for f in _nav_files(item)]


def test_the_tutorial_notebook_is_stored_without_outputs():
    notebook = json.loads((ROOT / "examples" / "tutorial.ipynb").read_text())
    code = [c for c in notebook["cells"] if c["cell_type"] == "code"]
    assert len(code) >= 6
    assert all(c["outputs"] == [] and c["execution_count"] is None for c in code)


def test_the_tutorial_writes_only_into_its_temporary_folder():
    """Every path the notebook writes is under ``work`` (a mkdtemp), removed at the end."""
    notebook = json.loads((ROOT / "examples" / "tutorial.ipynb").read_text())
    source = "\n".join("".join(c["source"]) for c in notebook["cells"] if c["cell_type"] == "code")
    assert 'work = Path(tempfile.mkdtemp(prefix="soapy_pwfs_tutorial_"))' in source
    assert 'os.environ.setdefault("SOAPY_PWFS_CACHE", str(work / "cache"))' in source
    assert "--out" in source and "str(run_dir)" in source and 'run_dir = work / "run"' in source
    assert not re.search(r"savefig|open\([^)]*['\"]w", source)
    assert source.rstrip().endswith("shutil.rmtree(work, ignore_errors=True)")


def test_every_docs_page_is_on_the_site():
    config = _mkdocs()
    assert config["strict"] is True and config["docs_dir"] == "docs"
    in_nav = set(_nav_files(config["nav"]))
    pages = {p.relative_to(ROOT / "docs").as_posix() for p in (ROOT / "docs").rglob("*.md")}
    assert pages == in_nav


def test_the_changelog_has_the_packages_version():
    text = (ROOT / "CHANGELOG.md").read_text()
    assert "## [Unreleased]" in text
    assert re.search(rf"^## \[{re.escape(__version__)}\] - \d{{4}}-\d{{2}}-\d{{2}}", text, re.M)
    assert "## Version rule" in text
