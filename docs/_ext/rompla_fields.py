"""The ``fields`` directive: a table of a settings class's fields, generated from the code.

In a MyST page::

    ```{fields} rompla.phases.kipla.KiPLAConfig
    :exclude: planner
    ```

renders one row per field of the dataclass (for another class: per keyword of its
``__init__``) with its name, type, default and description. Descriptions come from the class
docstring's ``Attributes:`` or ``Args:`` section (Google style) or its ``Parameters`` section
(NumPy style); an entry may name several fields (``low, high: ...``). Options:

- ``:exclude: a, b``: leave these fields out;
- ``:keys: module.NAME``: keep only the fields named in that iterable (e.g. the keys a task
  file knows), in the class's order;
- ``:no-defaults:``: no default column (where the class's defaults are not the file's);
- ``:derived: TASK PATH``: a column of the values :func:`rompla.derive_settings` gives for the
  built-in task ``TASK`` at ``PATH`` in the settings (``kipla.planner``; ``.`` for the
  :class:`~rompla.Settings` themselves), e.g. ``:derived: cartpole-swingup phase2.mpc``.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
import re
import textwrap
from typing import Any

from docutils import nodes
from docutils.parsers.rst import Parser, directives, roles
from docutils.parsers.rst.states import RSTState
from docutils.utils import new_document
from sphinx.application import Sphinx
from sphinx.util.docutils import SphinxDirective
from sphinx.util.parsing import nested_parse_to_nodes

__all__ = ["FieldsDirective", "field_descriptions", "field_rows", "import_object", "setup"]

# Section headers whose entries describe a class's fields or constructor arguments.
_GOOGLE_SECTIONS = ("Attributes:", "Args:", "Arguments:", "Parameters:")
_NUMPY_SECTIONS = ("Parameters", "Attributes")
_GOOGLE_ENTRY = re.compile(
    r"^(?P<names>\*{0,2}\w+(?:\s*,\s*\*{0,2}\w+)*)\s*(?:\([^)]*\))?:(?:\s+|$)"
)
_NUMPY_ENTRY = re.compile(r"^(?P<names>\w+(?:\s*,\s*\w+)*)\s*(?::.*)?$")


def import_object(path: str) -> Any:
    """``package.module.NAME`` (attributes may nest) imported."""
    parts = path.split(".")
    for split in range(len(parts) - 1, 0, -1):
        try:
            obj = importlib.import_module(".".join(parts[:split]))
        except ImportError:
            continue
        for part in parts[split:]:
            obj = getattr(obj, part)
        return obj
    raise ImportError(f"cannot import {path!r}")


def field_descriptions(cls: type) -> dict[str, str]:
    """Field name -> its description (reStructuredText) in ``cls``'s docstring."""
    lines = (inspect.getdoc(cls) or "").splitlines()
    out: dict[str, str] = {}
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.strip() in _GOOGLE_SECTIONS and not line.startswith(" "):
            i = _google_section(lines, i + 1, out)
        elif (
            line.strip() in _NUMPY_SECTIONS
            and i + 1 < len(lines)
            and re.fullmatch(r"-{3,}", lines[i + 1].strip())
        ):
            i = _numpy_section(lines, i + 2, out)
        else:
            i += 1
    return out


def _google_section(lines: list[str], i: int, out: dict[str, str]) -> int:
    """Reads the entries from ``lines[i]`` to the section's end; returns where it ends."""
    indent = None
    names: list[str] = []
    body: list[str] = []

    def flush() -> None:
        text = textwrap.dedent("\n".join(body)).strip()
        for name in names:
            out[name.lstrip("*")] = text

    while i < len(lines):
        line = lines[i]
        if line.strip() and not line.startswith(" "):
            break  # the next section, or prose after the section
        depth = len(line) - len(line.lstrip())
        if indent is None and line.strip():
            indent = depth
        match = _GOOGLE_ENTRY.match(line.strip()) if line.strip() and depth == indent else None
        if match:
            flush()
            names = [n.strip() for n in match["names"].split(",")]
            body = [" " * (indent + 4) + line.strip()[match.end() :]]
        else:
            body.append(line)
        i += 1
    flush()
    return i


def _numpy_section(lines: list[str], i: int, out: dict[str, str]) -> int:
    names: list[str] = []
    body: list[str] = []

    def flush() -> None:
        text = textwrap.dedent("\n".join(body)).strip()
        for name in names:
            out[name] = text

    while i < len(lines):
        line = lines[i]
        if i + 1 < len(lines) and re.fullmatch(r"-{3,}", lines[i + 1].strip()):
            break  # the next section's header
        match = _NUMPY_ENTRY.match(line) if line.strip() and not line.startswith(" ") else None
        if match:
            flush()
            names = [n.strip() for n in match["names"].split(",")]
            body = []
        else:
            body.append(line)
        i += 1
    flush()
    return i


def field_rows(cls: type) -> list[tuple[str, str, str | None]]:
    """``(name, type, default)`` per field (None: required)."""
    if dataclasses.is_dataclass(cls):
        return [(f.name, _type(f.type), _default(f)) for f in dataclasses.fields(cls)]
    rows = []
    for p in inspect.signature(cls).parameters.values():
        if p.kind in (p.VAR_POSITIONAL, p.VAR_KEYWORD):
            continue
        default = None if p.default is p.empty else repr(p.default)
        annotation = "" if p.annotation is p.empty else _type(p.annotation)
        rows.append((p.name, annotation, default))
    return rows


def _type(annotation: object) -> str:
    # With ``from __future__ import annotations`` the annotation is already its source text.
    return annotation if isinstance(annotation, str) else inspect.formatannotation(annotation)


def _default(f: dataclasses.Field) -> str | None:
    if f.default is not dataclasses.MISSING:
        return _short(f.default)
    if f.default_factory is dataclasses.MISSING:
        return None
    return _short(f.default_factory())


def _short(value: object) -> str:
    """``repr(value)``, but a nested config only with the fields that differ from its class's
    defaults: ``GeneticConfig(max_generations=10)``, not all eleven."""
    if not (dataclasses.is_dataclass(value) and not isinstance(value, type)):
        return repr(value)
    try:
        plain = type(value)()
    except (TypeError, ValueError):
        return repr(value)
    changed = [
        f"{f.name}={getattr(value, f.name)!r}"
        for f in dataclasses.fields(value)
        if _differs(getattr(value, f.name), getattr(plain, f.name))
    ]
    return f"{type(value).__name__}({', '.join(changed)})"


def _differs(a: object, b: object) -> bool:
    try:
        return bool(a != b)
    except ValueError:  # arrays: an element-wise answer
        return True


def _cell(text: str) -> list[str]:
    """A list-table cell's lines: the text's lines under the cell's bullet."""
    lines = text.splitlines() or [""]
    return [f"     - {lines[0]}".rstrip(), *(f"       {line}".rstrip() for line in lines[1:])]


class FieldsDirective(SphinxDirective):
    """``fields CLASS``: the table of ``CLASS``'s fields (see the module docstring)."""

    required_arguments = 1
    option_spec = {  # noqa: RUF012 (docutils' own class attribute)
        "exclude": directives.unchanged,
        "keys": directives.unchanged,
        "no-defaults": directives.flag,
        "derived": directives.unchanged,
    }

    def run(self) -> list[nodes.Node]:
        path = self.arguments[0]
        try:
            cls = import_object(path)
        except (ImportError, AttributeError) as err:
            raise self.error(f"fields: {err}") from err
        rows = field_rows(cls)
        exclude = {n.strip() for n in self.options.get("exclude", "").split(",") if n.strip()}
        unknown = exclude - {name for name, _, _ in rows}
        if unknown:
            raise self.error(f"fields: {path} has no field(s) {sorted(unknown)} to exclude")
        keys = self.options.get("keys")
        if keys:
            try:
                known = set(import_object(keys.strip()))
            except (ImportError, AttributeError) as err:
                raise self.error(f"fields: {err}") from err
            rows = [row for row in rows if row[0] in known]
        rows = [row for row in rows if row[0] not in exclude]
        described = field_descriptions(cls)
        defaults = "no-defaults" not in self.options
        derived = self._derived(rows) if "derived" in self.options else None
        header = ["field", "type"]
        header += ["default"] if defaults else []
        header += [f"derived ({self.options['derived'].split()[0]})"] if derived else []
        header.append("description")
        widths = {2: "15 85", 3: "15 20 65", 4: "15 20 15 50", 5: "14 16 14 14 42"}
        text = [".. list-table::", "   :header-rows: 1", f"   :widths: {widths[len(header)]}", ""]
        text.append("   * - " + header[0])
        text += [f"     - {h}" for h in header[1:]]
        for name, annotation, default in rows:
            text.append(f"   * - ``{name}``")
            text += _cell(f"``{annotation}``" if annotation else "")
            if defaults:
                text += _cell("required" if default is None else f"``{default}``")
            if derived:
                text += _cell(f"``{derived[name]}``")
            text += _cell(described.get(name, ""))
        self.env.note_dependency(inspect.getsourcefile(cls) or "")
        return self._parse_rst("\n".join(text))

    def _derived(self, rows: list[tuple[str, str, str | None]]) -> dict[str, str]:
        """Each row's value in the derived settings of ``:derived: TASK PATH``."""
        from rompla.phases.settings import derive_settings
        from rompla.tasks.registry import make

        try:
            task_name, path = self.options["derived"].split()
        except ValueError:
            raise self.error("fields: :derived: takes a built-in task and a path") from None
        value: object = derive_settings(*make(task_name))
        for part in [] if path == "." else path.split("."):
            value = value[part] if isinstance(value, dict) else getattr(value, part)
        out = {}
        for name, _, default in rows:
            if isinstance(value, dict):  # LWPR's keywords: those not given keep LWPR's default
                out[name] = _short(value[name]) if name in value else str(default)
            else:
                out[name] = _short(getattr(value, name))
            if len(out[name]) > 40 and dataclasses.is_dataclass(getattr(value, name, None)):
                out[name] = f"{type(getattr(value, name)).__name__}(...)"
        return out

    def _parse_rst(self, text: str) -> list[nodes.Node]:
        """The table (and the docstrings' markup in it) parsed as reStructuredText, in an RST
        page or a MyST one (whose own nested parse would read Markdown)."""
        if isinstance(self.state, RSTState):
            return nested_parse_to_nodes(self.state, text)
        document = new_document(self.state.document["source"], self.state.document.settings)
        document.reporter = self.state.document.reporter
        # Parsing a document resets the default role; the page's own must survive.
        blank = roles._roles.get("")
        Parser().parse(text, document)
        if blank is not None:
            roles._roles[""] = blank
        return list(document.children)


def setup(app: Sphinx) -> dict[str, object]:
    app.add_directive("fields", FieldsDirective)
    return {"version": "1", "parallel_read_safe": True, "parallel_write_safe": True}
