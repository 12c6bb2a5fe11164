"""No file of the repository refers to a path outside it.

The project's own statement of its model is docs/model.md; the code, docs, tests and scripts cite
that page, never a file that only exists beside the repository on some machine. This test reads
every file git tracks (and every untracked one it would commit), skips binary ones, and fails
naming the file and line of each reference to an outside path.

The forbidden tokens are built from pieces so that this file does not contain them itself.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent

# Each pattern with the reason it is refused.
SHARED = "sha" + "red"
FORBIDDEN = (
    (re.escape(".." + "/" + SHARED), "a sibling directory of the repository"),
    (re.escape(SHARED + "/" + "spec"), "the external specification"),
    (re.escape(SHARED + "/" + "paper"), "the paper's source outside the repository"),
    # Upper case only: the project's own page is docs/model.md.
    (re.escape("MODEL" + ".md"), "the external specification (cite docs/model.md)"),
    (re.escape("/" + "work" + "/"), "an absolute path of one machine"),
)
PATTERN = re.compile("|".join(f"(?:{p})" for p, _ in FORBIDDEN))


def outside_references(text: str) -> list[tuple[int, str]]:
    """(line number, line) of every line of `text` that names a forbidden path."""
    return [
        (number, line.strip())
        for number, line in enumerate(text.splitlines(), start=1)
        if PATTERN.search(line)
    ]


def _repository_files() -> list[Path]:
    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout: the files of the repository are not known")
    listed = subprocess.run(
        ["git", "ls-files", "-z", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT,
        capture_output=True,
        check=True,
    ).stdout.decode("utf-8", errors="surrogateescape")
    paths = sorted({name for name in listed.split("\0") if name})
    return [ROOT / name for name in paths if ".git" not in Path(name).parts]


def _text_of(path: Path) -> str | None:
    """The file's text, or None for a binary file or one that is not a plain file."""
    if not path.is_file() or path.is_symlink():
        return None
    data = path.read_bytes()
    if b"\0" in data[:8192]:
        return None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        return None


@pytest.mark.parametrize(
    "line",
    [
        "see .." + "/" + SHARED + "/notes.txt",
        "the rules of " + SHARED + "/" + "spec/x",
        "the source in " + SHARED + "/" + "paper/x.tex",
        "as MODEL" + ".md rule 2 says",
        "open('/" + "work" + "/main/x')",
    ],
)
def test_the_check_catches_each_forbidden_path(line):
    assert outside_references("fine\n" + line + "\n") == [(2, line)]


def test_the_check_allows_the_projects_own_page():
    assert outside_references("docs/model.md rule 2; [rule 6](model.md); /tmp/x; shared") == []


def test_no_file_refers_to_a_path_outside_the_repository():
    files = _repository_files()
    assert files, "git lists no files"
    found = []
    for path in files:
        text = _text_of(path)
        if text is None:
            continue
        relative = path.relative_to(ROOT).as_posix()
        found.extend(f"{relative}:{number}: {line}" for number, line in outside_references(text))
    assert not found, "references to paths outside the repository:\n" + "\n".join(found)
