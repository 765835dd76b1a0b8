"""A griffe extension for the API reference (mkdocs.yml): our docstrings name code with Sphinx roles
(:class:`Timing`, :func:`step`), which Markdown would show as the role's text before a code span; the
reference shows the code span alone."""

from __future__ import annotations

import re
from typing import Any

import griffe

_ROLE = re.compile(r":(?:class|func|meth|mod|attr|data|exc|obj|const):(`[^`]+`)")


class SphinxRoles(griffe.Extension):
    """Strip the role from every docstring as griffe loads it."""

    def on_object(self, *, obj: griffe.Object, loader: griffe.GriffeLoader, **kwargs: Any) -> None:
        """Drop the roles once the object is loaded, before mkdocstrings renders its docstring."""
        if obj.docstring is not None:
            obj.docstring.value = _ROLE.sub(r"\1", obj.docstring.value)
