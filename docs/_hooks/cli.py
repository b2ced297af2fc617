"""mkdocs hooks of the site (mkdocs.yml ``hooks:``).

* The command-line reference is generated at build time from the commands themselves: a page
  line ``<!-- cli-reference -->`` becomes one section per ``python -m jaxgrasp.X`` with its
  ``--help`` text, so the page follows every change of the argparse parsers. A command module
  ``jaxgrasp.cli.X`` that exposes ``build_parser()`` (returning an ``argparse.ArgumentParser``)
  is read through it; any other is run in-process as ``main(["--help"])`` with its output
  captured (argparse's ``SystemExit`` caught).
* Sphinx-style roles left in docstrings (``:func:`name```) render as plain code, and a
  paragraph that ends in reStructuredText's ``::`` before a literal block ends in ``:``.
"""

from __future__ import annotations

import contextlib
import html
import importlib
import io
import os
import pkgutil
import re
from pathlib import Path

MARKER = "<!-- cli-reference -->"
_ISSUE = re.compile(r" ?\((?:see )?issues? [0-9][0-9, and]*\)")
"""Tracker references ("(issue 16)") in a command's help: internal, left off the user's page."""
_ROLE = re.compile(r":(?:py:)?(?:func|class|mod|meth|data|attr|exc|obj|const):<code>~?([^<]*)</code>")


def commands() -> list[str]:
    """The X of every ``python -m jaxgrasp.X`` that has a ``main`` in ``jaxgrasp.cli.X``, sorted."""
    import jaxgrasp
    import jaxgrasp.cli

    root = Path(jaxgrasp.__file__).parent
    out = []
    for mod in pkgutil.iter_modules(jaxgrasp.cli.__path__):
        entry = root / f"{mod.name}.py"
        if not (entry.is_file() or (root / mod.name / "__main__.py").is_file()):
            continue
        if hasattr(importlib.import_module(f"jaxgrasp.cli.{mod.name}"), "main"):
            out.append(mod.name)
    return sorted(out)


def help_text(name: str) -> str:
    """The ``--help`` output of ``python -m jaxgrasp.<name>``."""
    mod = importlib.import_module(f"jaxgrasp.cli.{name}")
    old = os.environ.get("COLUMNS")
    os.environ["COLUMNS"] = "100"        # argparse wraps at the terminal width: fix it for the page
    try:
        build = getattr(mod, "build_parser", None)
        if callable(build):
            text = build().format_help()
        else:
            buf = io.StringIO()
            with contextlib.redirect_stdout(buf), contextlib.redirect_stderr(io.StringIO()):
                try:
                    mod.main(["--help"])
                except SystemExit:
                    pass
            text = buf.getvalue()
    finally:
        if old is None:
            os.environ.pop("COLUMNS", None)
        else:
            os.environ["COLUMNS"] = old
    if not text.strip():
        raise RuntimeError(f"python -m jaxgrasp.{name} --help printed nothing")
    return _ISSUE.sub("", text).rstrip()


def reference_markdown() -> str:
    parts = []
    for name in commands():
        body = help_text(name).replace("```", "` ` `")
        parts.append(f"## `python -m jaxgrasp.{name}` {{#{name}}}\n\n```text\n{body}\n```\n")
    return "\n".join(parts)


def on_page_markdown(markdown, page, config, files, **kwargs):
    if MARKER in markdown:
        markdown = markdown.replace(MARKER, reference_markdown())
    return markdown


def on_page_content(content, page, config, files, **kwargs):
    content = _ROLE.sub(lambda m: f"<code>{m.group(1)}</code>", content)
    return content.replace("::</p>", ":</p>")


if __name__ == "__main__":       # print the reference (a check without mkdocs)
    print(html.unescape(reference_markdown()))
