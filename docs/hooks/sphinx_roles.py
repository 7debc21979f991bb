"""mkdocs hook: Sphinx roles of the docstrings (``:func:`x` ``) shown as plain code.

mkdocstrings renders a role's target as code but leaves the role's name before it
(":func:<code>x</code>"); the docstrings keep their Sphinx roles, which their readers
in an editor expect, and the site drops the role names.
"""

from __future__ import annotations

import re

_ROLE = re.compile(r":(?:func|class|meth|data|attr|mod|exc|obj):(?=<code)")


def on_page_content(html: str, **kwargs) -> str:
    """Remove the role names left in front of rendered code spans."""
    return _ROLE.sub("", html)
