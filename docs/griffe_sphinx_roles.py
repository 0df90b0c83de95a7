"""A griffe extension for the API reference (``mkdocs.yml``): the docstrings' Sphinx roles become cross-references.

lfnet's docstrings name other objects the Sphinx way (:func:`lfnet.render.render`,
:class:`~lfnet.camera.LightFieldCamera`, :data:`TERMS` relative to the module); mkdocstrings reads Markdown. In the
docstrings of the objects the reference renders (the ``:::`` lines of ``docs/reference.md`` and their members), each
role is rewritten:

- a target the reference renders → a link (mkdocs-autorefs; one that does not resolve fails the strict build);
- a target that exists in lfnet without a page of its own → its name as code;
- a target that names nothing → a warning, which fails ``mkdocs build --strict``: a broken reference.

Doctest lines (``>>>``) are fenced as ``pycon`` (Markdown would read them as quotes) and an RST ``::`` before an
indented block becomes ``:``.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import griffe

import lfnet  # torch-free: only the table of the public names

# under mkdocs' logger, so that --strict counts the warnings
log = logging.getLogger("mkdocs.plugins.lfnet_sphinx_roles")

ROLE = re.compile(r":(?:py:)?(?:func|class|meth|mod|data|attr|exc|obj|const):`(~?)([^`]+)`")
DIRECTIVE = re.compile(r"^:::\s+(\S+)", re.MULTILINE)
#: roots whose names must resolve; anything else (torch, numpy, ...) is shown as code
OWN = ("lfnet", "data_gen")
#: public name → the module that defines it (``None``: ``lfnet.render``, the subpackage itself, found as it is)
PUBLIC = lfnet._PUBLIC


class SphinxRoles(griffe.Extension):
    """Options: ``reference`` — the page whose ``:::`` lines say what is rendered (default ``docs/reference.md``)."""

    def __init__(self, reference: str = "docs/reference.md") -> None:
        super().__init__()
        self.rendered = DIRECTIVE.findall(Path(reference).read_text())

    def on_package(self, *, pkg: griffe.Module, loader: griffe.GriffeLoader, **kwargs) -> None:
        if pkg.name != "lfnet":
            return
        self.collection = loader.modules_collection
        self.pages = {self._final(p) or p for p in self.rendered}
        for path in self.rendered:
            obj = self._get(path)
            if obj is not None:
                self._rewrite(obj)

    # ------------------------------------------------------------------------------------------------ lookups
    def _get(self, path: str):
        try:
            return self.collection.get_member(path)
        except (KeyError, ValueError, griffe.AliasResolutionError, griffe.CyclicAliasError):
            return None

    def _final(self, path: str) -> str | None:
        """The path where ``path``'s object is defined (through aliases), or ``None`` when it names nothing."""
        obj = self._get(path)
        if obj is None:
            return None
        try:
            return obj.final_target.path if obj.is_alias else obj.path
        except (griffe.AliasResolutionError, griffe.CyclicAliasError):
            return None

    def _resolve(self, name: str, scope) -> str | None:
        """``name`` as a full path: absolute, or relative to ``scope`` (its module's names, then its own members)."""
        head, _, rest = name.partition(".")
        first, _, more = rest.partition(".")
        if head == "lfnet" and PUBLIC.get(first):  # the top level loads its names lazily (lfnet._PUBLIC)
            return self._final(".".join(p for p in (PUBLIC[first], first, more) if p))
        if head in OWN:
            return self._final(name)
        for where in (scope, scope.module):
            head, _, rest = name.partition(".")
            try:
                full = where.resolve(head)
            except griffe.NameResolutionError:
                continue
            return self._final(f"{full}.{rest}" if rest else full)
        return None

    def _on_page(self, path: str) -> bool:
        return any(path == p or path.startswith(p + ".") for p in self.pages)

    # ---------------------------------------------------------------------------------------------- rewriting
    def _rewrite(self, obj) -> None:
        if obj.is_alias:
            try:
                obj = obj.final_target
            except (griffe.AliasResolutionError, griffe.CyclicAliasError):
                return
        if obj.docstring is not None:
            obj.docstring.value = self._markdown(obj.docstring.value, obj)
        for name, member in obj.members.items():
            if not name.startswith("_") or name == "__init__":
                self._rewrite(member)

    def _markdown(self, text: str, scope) -> str:
        def role(match: re.Match) -> str:
            short, target = match.group(1) == "~", match.group(2).strip()
            title, angle = re.fullmatch(r"(.*?)\s*<(.+)>", target).groups() if target.endswith(">") else (None, None)
            target = angle or target
            label = title or (target.rsplit(".", 1)[-1] if short else target)
            path = self._resolve(target, scope)
            if path is None:
                if target.split(".")[0] in OWN or "." not in target:
                    log.warning(f"{scope.path}: the docstring names {target!r}, which is nothing in lfnet")
                return f"`{label}`"
            return f"[`{label}`][{path}]" if self._on_page(path) else f"`{label}`"

        lines, out, fence = ROLE.sub(role, text).splitlines(), [], None
        for line in lines:
            stripped = line.lstrip()
            if stripped.startswith(">>>") and fence is None:
                fence = line[: len(line) - len(stripped)]
                out.append(f"{fence}```pycon")
            elif fence is not None and not stripped:
                out.append(f"{fence}```")
                fence = None
            out.append(line)
        if fence is not None:
            out.append(f"{fence}```")
        return re.sub(r"(\S)::$", r"\1:", "\n".join(out), flags=re.MULTILINE)
