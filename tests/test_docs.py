"""The documentation holds: its links resolve, it cites nothing outside the repository, the
README stays short, the site builds with warnings as errors, and every code block of the
tutorials (and the README's Python example) runs.

A tutorial's blocks run in order in a fresh temporary folder that holds a copy of
``examples/``: a ``bash`` block line by line through ``bash -c`` (``avo-verify`` is this
checkout's CLI; a line may end with ``# exit N`` when N is the exit code it must give, 0
otherwise), a ``python`` block with ``exec`` in a fresh namespace, and a ``toml`` or ``python``
block whose first line is ``# file: NAME`` is written to ``NAME`` instead. Other blocks
(``text``, ``yaml``, excerpts) are output or excerpts and are not run; a test checks that no
command hides in them.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
README = ROOT / "README.md"
TUTORIALS = sorted((DOCS / "tutorials").glob("*.md"))

FENCE = re.compile(
    r"^(?P<fence>```+|~~~+)(?P<info>[^\n`]*)\n(?P<body>.*?)^(?P=fence)[ \t]*$", re.M | re.S
)
LINK = re.compile(r"!?\[[^\]]*\]\((?P<target>[^)\s]+)(?:\s+\"[^\"]*\")?\)")
DOC_ROLE = re.compile(r"\{doc\}`(?:[^`<]*<)?(?P<target>[^`>]+)>?`")
FILE_MARK = re.compile(r"^# file: (?P<name>\S+)\n")
EXIT_MARK = re.compile(r"\s+#\s*exit\s+(?P<code>\d+)\s*$")


def markdown_files() -> list[Path]:
    """README.md and every Markdown page of the documentation."""
    return [README, *sorted(p for p in DOCS.rglob("*.md") if "_build" not in p.parts)]


def blocks(text: str) -> list[tuple[str, str]]:
    """The fenced code blocks of a Markdown text as ``(language, body)``, in order."""
    return [(m["info"].strip().split(" ")[0], m["body"]) for m in FENCE.finditer(text)]


def prose(text: str) -> str:
    """The text without its fenced blocks and inline code (links there are not links)."""
    text = FENCE.sub("", text)
    return re.sub(r"``[^`]*``|`[^`\n]*`", "", text)


# --- fast checks --------------------------------------------------------------------------


def missing_links(page: Path, text: str) -> list[str]:
    """The relative links (Markdown links, images, ``{doc}`` roles) of ``text``, a page at
    ``page``, whose target does not exist."""
    missing = []
    for m in LINK.finditer(prose(text)):
        target = m["target"].split("#", 1)[0]
        if not target or re.match(r"^[a-z][a-z0-9+.-]*:", target):  # anchors, http:, mailto:
            continue
        if not (page.parent / target).exists():
            missing.append(m["target"])
    for m in DOC_ROLE.finditer(text):
        target = m["target"].strip()
        base = DOCS if target.startswith("/") else page.parent
        if not (base / (target.lstrip("/") + ".md")).is_file():
            missing.append("{doc}" + target)
    return missing


@pytest.mark.parametrize("page", markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_relative_link_points_to_a_file_that_exists(page: Path) -> None:
    missing = missing_links(page, page.read_text(encoding="utf-8"))
    assert not missing, f"{page.relative_to(ROOT)}: links to missing files: {missing}"


def test_the_link_check_catches_a_missing_file() -> None:
    page = DOCS / "tutorials" / "study.md"
    text = (
        "[ok](../study-spec.md) ![ok](../figures/report.png) {doc}`../campaign-spec` "
        "[web](https://example.org/x.md) [anchor](#top) `[code](nowhere.md)` "
        "[gone](../nowhere.md) {doc}`gone-too`"
    )
    assert missing_links(page, text) == ["../nowhere.md", "{doc}gone-too"]


OUTSIDE = [
    (re.compile(r"DESIGN\s+section", re.I), "cites DESIGN, a document outside the repository"),
    (re.compile(r"\.\./shared"), "cites ../shared, outside the repository"),
    (
        re.compile(r"(?<![\d.:])(?:[01]?\d|2[0-3]):[0-5]\d(?::[0-5]\d)?(?![\d:])(?:\s*UTC)?"),
        "a time of day",
    ),
    (re.compile(r"\b20\d\d-[01]\d-[0-3]\d\b"), "a date"),
    (re.compile(r"\b(?:this|last|that) session\b", re.I), "a session"),
    (re.compile(r"\bload average\b|\bat load\b", re.I), "machine load"),
    (re.compile(r"\bidle machine\b|\bmachine (?:otherwise )?idle\b|, idle\b", re.I), "load"),
]


@pytest.mark.parametrize("page", markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_no_page_cites_a_document_outside_the_repository_or_a_time(page: Path) -> None:
    """README.md and docs/ only: the Python sources still carry citations that go later."""
    found = []
    for n, line in enumerate(page.read_text(encoding="utf-8").splitlines(), 1):
        for pattern, what in OUTSIDE:
            if m := pattern.search(line):
                found.append(f"line {n}: {what}: {m.group(0)!r}")
    assert not found, f"{page.relative_to(ROOT)}:\n" + "\n".join(found)


@pytest.mark.parametrize(
    "line, bad",
    [
        ("see " + "DESIGN" + " section 6", True),  # split: this file cites nothing
        ("(../shared/notes.md)", True),
        ("run at 06:19 UTC", True),
        ("00:13:41 to 00:54:04", True),
        ("on 2026-12-15", True),
        ("before this session's changes", True),
        ("load average 1.06", True),
        ("dask://HOST:8786", False),
        ("a ratio of 3.27 over 10 rows", False),
        ("`psi +/- pi`, seeds 0..9", False),
    ],
)
def test_the_citation_check_catches_what_it_should(line: str, bad: bool) -> None:
    assert any(p.search(line) for p, _ in OUTSIDE) == bad


def test_readme_is_short_and_starts_with_the_two_commands() -> None:
    text = README.read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 150
    bash = [body.strip() for lang, body in blocks(text) if lang == "bash"]
    assert bash[:2] == [
        "pip install -e . && avo-verify compare paper --out out/paper-compare",
        "pip install -e '.[test]' && python -m pytest -n 2",
    ]
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert bash[1] in ci, ".ci/run runs exactly the README's test command"


def test_the_readme_lists_every_registered_method() -> None:
    from avo_verify.registry import available

    text = README.read_text(encoding="utf-8")
    rows = set(re.findall(r"^\| `([a-z][a-z0-9-]*)` \|", text, re.M))
    assert rows == set(available())


@pytest.mark.parametrize("page", TUTORIALS, ids=lambda p: p.name)
def test_no_command_hides_in_a_block_that_does_not_run(page: Path) -> None:
    """A tutorial shows commands only in blocks the tests run."""
    for lang, body in blocks(page.read_text(encoding="utf-8")):
        if lang in ("bash", "python"):
            continue
        assert not re.search(r"^\s*(?:\$ )?avo-verify ", body, re.M), (
            f"{page.name}: an avo-verify command in a {lang or 'plain'} block, which does not run"
        )


def test_every_tutorial_has_blocks_that_run() -> None:
    names = {p.stem for p in TUTORIALS}
    assert {
        "compare-methods",
        "study",
        "rare-failure",
        "gate-ci",
        "own-controller",
        "recorded-tracks",
    } <= names
    for page in TUTORIALS:
        langs = [lang for lang, body in blocks(page.read_text(encoding="utf-8"))]
        assert "bash" in langs, page.name


# --- the build and the tutorials ------------------------------------------------------------


@pytest.mark.slow
def test_the_site_builds_with_warnings_as_errors(tmp_path: Path) -> None:
    pytest.importorskip("sphinx", reason="the docs build needs the test extra's sphinx")
    r = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-q", "-b", "html", "-d",
         str(tmp_path / "doctrees"), str(DOCS), str(tmp_path / "html")],
        cwd=ROOT, capture_output=True, text=True, env=_env(tmp_path), check=False,
    )  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    html = (tmp_path / "html" / "reference" / "cli.html").read_text(encoding="utf-8")
    assert "--noise-sigma" in html, "the CLI reference is generated from build_parser"
    assert "avo_verify.api.compare" in (tmp_path / "html/reference/api.html").read_text("utf-8")
    results = (tmp_path / "html" / "results" / "index.html").read_text(encoding="utf-8")
    assert "clean_ratio" in results, "the results tables are generated from the JSON files"


def _env(tmp: Path) -> dict[str, str]:
    """The environment of a tutorial command: this checkout first, ``avo-verify`` its CLI."""
    bin_dir = tmp / ".bin"
    bin_dir.mkdir(exist_ok=True)
    # -P: the folder a command runs in is not on sys.path, as for the installed console script
    (bin_dir / "avo-verify").write_text(
        f'#!/bin/sh\nexec "{sys.executable}" -P -m avo_verify.cli "$@"\n', encoding="utf-8"
    )
    (bin_dir / "python").write_text(f'#!/bin/sh\nexec "{sys.executable}" "$@"\n', "utf-8")
    for f in bin_dir.iterdir():
        f.chmod(0o755)
    env = dict(os.environ)
    env["PATH"] = f"{bin_dir}{os.pathsep}{env.get('PATH', '')}"
    env["MPLBACKEND"] = "Agg"
    return env


def _commands(body: str) -> list[tuple[str, int]]:
    """The logical lines of a bash block with the exit code each must give."""
    out: list[tuple[str, int]] = []
    for line in body.replace("\\\n", " ").splitlines():
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        code = 0
        if m := EXIT_MARK.search(line):
            code, line = int(m["code"]), line[: m.start()]
        out.append((line.strip(), code))
    return out


def _run_page(text: str, where: str, tmp: Path, monkeypatch: pytest.MonkeyPatch) -> int:
    """Run every block of a page in ``tmp``; the number of blocks run."""
    env = _env(tmp)
    # the commands import this checkout; PYTHONPATH a command sets goes after it
    paths = [str(ROOT), *filter(None, env.get("PYTHONPATH", "").split(os.pathsep))]
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join(paths))
    env["PYTHONPATH"] = os.environ["PYTHONPATH"]
    monkeypatch.chdir(tmp)
    ran = 0
    for n, (lang, body) in enumerate(blocks(text), 1):
        if lang in ("toml", "python") and (m := FILE_MARK.match(body)):
            (tmp / m["name"]).write_text(body[m.end() :], encoding="utf-8")
        elif lang == "bash":
            for line, code in _commands(body):
                cmd = line if "PYTHONPATH=" not in line else _keep_root(line)
                r = subprocess.run(
                    ["bash", "-c", cmd], cwd=tmp, env=env, capture_output=True, text=True,
                    timeout=300, check=False,
                )  # fmt: skip
                assert r.returncode == code, (
                    f"{where}, block {n}: `{line}` exited {r.returncode}, expected {code}\n"
                    f"stdout:\n{r.stdout[-3000:]}\nstderr:\n{r.stderr[-3000:]}"
                )
            ran += 1
        elif lang == "python":
            before = set(sys.modules)
            try:
                exec(compile(body, f"{where} block {n}", "exec"), {"__name__": "__main__"})
            finally:
                for name in set(sys.modules) - before:
                    file = getattr(sys.modules[name], "__file__", None) or ""
                    if file.startswith(str(tmp)):
                        del sys.modules[name]
            ran += 1
    return ran


def _keep_root(line: str) -> str:
    """``PYTHONPATH=X cmd`` -> ``PYTHONPATH=X:$PYTHONPATH cmd`` (this checkout stays found)."""
    return re.sub(r"\bPYTHONPATH=(\S+)", r'PYTHONPATH=\1:"$PYTHONPATH"', line)


@pytest.mark.slow
@pytest.mark.parametrize("page", TUTORIALS, ids=lambda p: p.name)
def test_every_block_of_the_tutorial_runs(
    page: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    shutil.copytree(ROOT / "examples", tmp_path / "examples")
    monkeypatch.syspath_prepend(str(ROOT))
    ran = _run_page(page.read_text(encoding="utf-8"), page.name, tmp_path, monkeypatch)
    assert ran >= 1


@pytest.mark.slow
def test_the_readme_python_example_runs_as_written(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    text = README.read_text(encoding="utf-8")
    python = [body for lang, body in blocks(text) if lang == "python"]
    assert len(python) == 1
    monkeypatch.chdir(tmp_path)
    namespace: dict[str, object] = {"__name__": "__main__"}
    exec(compile(python[0], "README.md", "exec"), namespace)
    cmp = namespace["cmp"]
    assert list(cmp.table["method"]) == ["avo", "vo-ua"]  # type: ignore[attr-defined]
    assert (tmp_path / "out" / "cmp" / "report.html").is_file()
    assert namespace["run"].metrics["reached_goal"] is True  # type: ignore[attr-defined]


def table_errors(text: str) -> list[str]:
    """Rows of the Markdown tables in ``text`` whose cell count differs from their header's."""
    header = None
    bad = []
    for n, line in enumerate(prose_lines(text), 1):
        if line is None or not line.startswith("|"):
            header = None
            continue
        cells = len(re.split(r"(?<!\\)\|", line.strip().strip("|")))
        if header is None:
            header = cells
        elif cells != header:
            bad.append(f"line {n}: {cells} cells, the header has {header}")
    return bad


@pytest.mark.parametrize("page", markdown_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_every_table_row_has_as_many_cells_as_its_header(page: Path) -> None:
    """A ``|`` inside a code span still splits a Markdown table cell (GFM); write ``‖``."""
    bad = table_errors(page.read_text(encoding="utf-8"))
    assert not bad, f"{page.relative_to(ROOT)}: " + "; ".join(bad)


def test_the_table_check_catches_a_pipe_in_a_code_span() -> None:
    good = "| a | b |\n|---|---|\n| `x` | `‖D‖` |\n"
    assert table_errors(good) == []
    assert table_errors(good.replace("‖D‖", "|D|")) == ["line 3: 4 cells, the header has 2"]
    assert table_errors("```\n| a |\n| b | c |\n```\n") == []


def prose_lines(text: str) -> list[str | None]:
    """The lines of a Markdown text, ``None`` inside fenced blocks (numbering kept)."""
    out: list[str | None] = []
    fence = False
    for line in text.splitlines():
        if line.startswith(("```", "~~~")):
            fence = not fence
            out.append(None)
            continue
        out.append(None if fence else line)
    return out


def test_the_architecture_page_names_every_module() -> None:
    """The module map of ``docs/explanation/architecture.md`` holds every module of the four
    packages (by file name, under its package), so it cannot fall behind the tree."""
    text = (DOCS / "explanation" / "architecture.md").read_text(encoding="utf-8")
    block = text[text.index("## The packages, module by module") :]
    missing = []
    for pkg in ("avo_verify", "comparators", "properties", "reports"):
        for path in sorted((ROOT / pkg).rglob("*.py")):
            if path.name == "__init__.py" and path.parent.name != pkg:
                name = path.parent.name + "/"
            elif path.name == "__init__.py":
                continue
            else:
                name = path.name
            if not re.search(rf"(?<![\w.]){re.escape(name)}", block):
                missing.append(str(path.relative_to(ROOT)))
    assert missing == []
