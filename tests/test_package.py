"""Package plumbing: the version has one source and internal modules do not need the face."""

import ast
import pathlib
import re

import soapy_pwfs
from soapy_pwfs._version import __version__

ROOT = pathlib.Path(__file__).resolve().parents[1]


def test_version_matches_pyproject():
    text = (ROOT / "pyproject.toml").read_text()
    declared = re.search(r'^version = "([^"]+)"', text, re.MULTILINE).group(1)
    assert declared == __version__ == soapy_pwfs.__version__


def test_no_internal_module_imports_the_package_face():
    """``from soapy_pwfs import name`` (not a submodule) would close loop -> build -> face."""
    offenders = []
    for path in (ROOT / "soapy_pwfs").rglob("*.py"):
        if path.name == "__init__.py" and path.parent.name == "soapy_pwfs":
            continue
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module == "soapy_pwfs":
                package = ROOT / "soapy_pwfs"
                for alias in node.names:
                    is_module = (package / f"{alias.name}.py").exists() or (
                        package / alias.name
                    ).is_dir()
                    if not is_module:
                        offenders.append(f"{path.relative_to(ROOT)}:{node.lineno} {alias.name}")
    assert not offenders, offenders
