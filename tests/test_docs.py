"""The repository's text stands on its own: no citation of the design notes kept outside it, and every path or link
to a repository file, in the docs, docstrings, comments and configs, names a file (and a heading) that exists.

Scanned: every file ``git ls-files`` lists that reads as UTF-8 text. A path is a token with a directory part whose
first part is one of the repository's top-level directories (``docs/plant.md``, ``hsuav_torch/vehicle/aero.py``,
globs allowed), or anything under ``shared/`` (a folder outside the repository); a bare Markdown file name must be
a tracked file's name. A Markdown report the package writes (a quoted literal of its path or name in the package's
source, e.g. the modes report or the benchmark's page) is an output, not a missing file. Markdown links
``[text](target)`` resolve from the linking file's folder. An anchor after a Markdown path must match one of that
file's headings, slugged as GitHub does.
"""

from __future__ import annotations

import re
import subprocess
from functools import lru_cache
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
OUTSIDE_NOTES = "DESIGN" + ".md"  # spelled in two parts, so that this file does not cite it
_EXT = r"(?:md|py|yaml|yml|ipynb|toml|txt|json|csv|npz|png|mplstyle|cfg|sh)"
PATH = re.compile(r"(?<![\w./<{-])((?:\.\.?/)?[\w.-]+(?:/[\w.*-]+)*\." + _EXT + r")(#[\w-]+)?(?![\w/-])")
LINK = re.compile(r"\]\(([^)\s]+)\)")
HEADING = re.compile(r"^#{1,6}\s+(.*?)\s*#*\s*$")


@lru_cache(maxsize=1)
def tracked() -> tuple[str, ...]:
    """The repository's files (``git ls-files``); the tests skip outside a git checkout (an unpacked sdist)."""
    try:
        out = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout: no list of the repository's files")
    return tuple(out.split("\n")[:-1])


@lru_cache(maxsize=1)
def texts() -> dict[str, str]:
    """Tracked path -> its text, for the files that decode as UTF-8 without NUL bytes."""
    out = {}
    for name in tracked():
        path = ROOT / name
        if not path.is_file():
            continue  # a file deleted in the working tree, not yet committed
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:
            continue
        if "\0" not in text:
            out[name] = text
    return out


def slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, markup and punctuation dropped, spaces to hyphens."""
    text = re.sub(r"[`*_]|\[([^\]]*)\]\([^)]*\)", r"\1", heading).strip().lower()
    return re.sub(r"[^\w\- ]", "", text).replace(" ", "-")


@lru_cache(maxsize=None)
def anchors(path: Path) -> frozenset[str]:
    found, fenced = set(), False
    for line in path.read_text(encoding="utf-8").splitlines():
        if line.startswith("```"):
            fenced = not fenced
        m = None if fenced else HEADING.match(line)
        if m:
            found.add(slug(m.group(1)))
    return frozenset(found)


@lru_cache(maxsize=1)
def written_reports() -> frozenset[str]:
    """The ``.md`` files the package writes (``"modes.md"``, ``Path("docs/<report>.md")``: outputs of a command, not
    files of the repository), as the quoted literals of its source name them."""
    names = set()
    for name, text in texts().items():
        if name.startswith("hsuav_torch/") and name.endswith(".py"):
            names.update(re.findall(r"[\"']([\w./-]+\.md)[\"']", text))
    return frozenset(names)


def missing(target: str, anchor: str | None, here: Path) -> str | None:
    """Why ``target`` (a path, relative to ``here`` or to the root) does not resolve, or None when it does."""
    first = target.lstrip("./").split("/")[0]
    if first == "shared":
        return "a folder outside the repository"
    for base in (here, ROOT):
        hits = list(base.glob(target)) if "*" in target else [base / target]
        hits = [h for h in hits if h.exists() and (h.resolve().is_relative_to(ROOT))]
        if hits:
            if anchor and target.endswith(".md") and anchor not in anchors(hits[0]):
                return f"no heading with the anchor #{anchor}"
            return None
    return "no such file in the repository"


def test_no_citation_of_the_outside_design_notes() -> None:
    hits = [f"{name}:{i}" for name, text in texts().items()
            for i, line in enumerate(text.splitlines(), 1) if OUTSIDE_NOTES in line]
    assert not hits, f"{OUTSIDE_NOTES} is not in the repository; cite docs/controller.md or docs/plant.md: {hits}"


def test_paths_and_links_name_files_of_the_repository() -> None:
    files = tracked()
    tops = frozenset(n.split("/")[0] for n in files if "/" in n) | {"conf", "shared"}
    basenames = {n.rsplit("/", 1)[-1] for n in (*files, *written_reports())}
    problems = []
    for name, text in texts().items():
        here = (ROOT / name).parent
        for i, line in enumerate(text.splitlines(), 1):
            if name.endswith((".md", ".ipynb")):
                for m in LINK.finditer(line):
                    target, _, anchor = m.group(1).partition("#")
                    if re.match(r"^[a-z][a-z0-9+.-]*:", target) or not target:
                        if not target and anchor and name.endswith(".md") and anchor not in anchors(ROOT / name):
                            problems.append(f"{name}:{i}: #{anchor} (no heading with that anchor)")
                        continue
                    why = missing(target, anchor or None, here)
                    if why:
                        problems.append(f"{name}:{i}: {m.group(1)} ({why})")
            for m in PATH.finditer(line):
                target, anchor = m.group(1), (m.group(2) or "#")[1:] or None
                first = target.lstrip("./").split("/")[0]
                if target in written_reports():
                    continue
                if "/" in target and (first in tops or target.startswith("../")):
                    why = missing(target, anchor, here)
                elif "/" not in target and target.endswith(".md") and target not in basenames:
                    why = "no tracked file of that name"
                else:
                    continue
                if why:
                    problems.append(f"{name}:{i}: {target}{'#' + anchor if anchor else ''} ({why})")
    assert not problems, "references to files the repository does not contain:\n" + "\n".join(problems)


@pytest.mark.parametrize("heading, expected", [
    ("Step 1: flight path", "step-1-flight-path"),
    ("Departures from the paper, and why", "departures-from-the-paper-and-why"),
    ("`hsuav-plot` options", "hsuav-plot-options"),
])
def test_slug_is_githubs(heading: str, expected: str) -> None:
    assert slug(heading) == expected
