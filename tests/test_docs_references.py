"""Every reference in the repository points inside it: no paths outside the repo, every named `.md` file
exists, every `NAME.md §N` names a section that exists, and bare `§N` (the algorithm sections) exist too."""

from __future__ import annotations

import functools
import re
import struct
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TEXT_SUFFIXES = {".py", ".md", ".toml", ".cfg", ".txt", ".json", ".yaml", ".yml", ""}
OUTSIDE = re.compile(r"\.\./shared|shared/spec|shared/DESIGN|/work/|\bspec/ALGORITHMS")
# a document named in prose (`README.md`, `docs/mavlink.md`) or linked (`](algorithms.md#...)`); bare
# lowercase names such as report.md are files the program writes, not references
MD_NAME = re.compile(r"(?<![\w/.-])((?:[\w-]+/)+[\w-]+\.md|[A-Z][\w-]*\.md)\b|\]\(((?:[\w.-]+/)*[\w-]+\.md)")
SECTION_REF = re.compile(r"((?:[\w-]+/)*[\w-]+\.md) (§\d+(?:\.\d+)*(?:(?:, |–| and )§\d+(?:\.\d+)*)*)")
# a bare § continues a named reference (", §3", "–§3", " and §3") or cites a book ("*Title*, §11.6")
BARE_SECTION = re.compile(r"(?<!\.md )(?<!–)(?<!, )(?<! and )(?<!\*, )(?<!\*,\n)§(\d+(?:\.\d+)*)")
NUMBER = re.compile(r"§(\d+(?:\.\d+)*)")
ALGORITHMS = "docs/algorithms.md"


def _index_paths() -> list[str]:
    """The paths in git's index (what `git ls-files` prints), read from the index file itself: the fast
    run (`-m "not integration"`) starts no process, and this list is needed while collecting."""
    git = ROOT / ".git"
    if git.is_file():  # a worktree: ".git" names its git directory
        git = Path(git.read_text().split("gitdir:", 1)[1].strip())
    data = (git / "index").read_bytes()
    signature, version, count = struct.unpack(">4sII", data[:12])
    assert signature == b"DIRC" and version in (2, 3), f"unsupported git index version {version}"
    paths, at = [], 12
    for _ in range(count):
        flags = struct.unpack(">H", data[at + 60:at + 62])[0]
        start = at + 62 + (2 if flags & 0x4000 else 0)  # v3: extended flags
        end = data.index(b"\0", start)
        paths.append(data[start:end].decode())
        at += (end - at + 8) // 8 * 8  # entries are NUL-padded to a multiple of 8 bytes
    return paths


def _tracked() -> list[Path]:
    me = Path(__file__).resolve()
    files = [ROOT / line for line in _index_paths()]
    return [f for f in files if f.suffix in TEXT_SUFFIXES and f.is_file() and f.resolve() != me]


def _resolve(name: str, where: Path) -> Path | None:
    """A referenced .md file: relative to the referring file, the repo root or docs/."""
    for base in (where.parent, ROOT, ROOT / "docs"):
        candidate = (base / name).resolve()
        if candidate.is_file() and ROOT in candidate.parents:
            return candidate
    return None


@functools.cache  # algorithms.md's headings are read once, not once per checked file
def _sections(md: Path) -> set[str]:
    """Numbers of the headings `## 2. Planners`, `### 2.1 The APF force model`, ..."""
    found = set()
    for line in md.read_text(encoding="utf-8").splitlines():
        m = re.match(r"#+\s+(\d+(?:\.\d+)*)\.?\s", line)
        if m:
            found.add(m.group(1))
    return found


FILES = _tracked()


@pytest.mark.parametrize("path", FILES, ids=lambda p: str(p.relative_to(ROOT)))
def test_references_stay_inside_the_repository(path: Path) -> None:
    text = path.read_text(encoding="utf-8", errors="replace")
    where = str(path.relative_to(ROOT))
    outside = sorted({m.group(0) for m in OUTSIDE.finditer(text)})
    assert not outside, f"{where}: references outside the repository: {outside}"
    names = {m.group(1) or m.group(2) for m in MD_NAME.finditer(text)}
    missing = sorted(n for n in names if _resolve(n, path) is None)
    assert not missing, f"{where}: names markdown files that are not in the repository: {missing}"
    for m in SECTION_REF.finditer(text):
        target = _resolve(m.group(1), path)
        assert target is not None
        have = _sections(target)
        absent = [n for n in NUMBER.findall(m.group(2)) if n not in have]
        assert not absent, f"{where}: {m.group(0)!r} names sections {absent} that {m.group(1)} lacks"
    bare = [n for n in BARE_SECTION.findall(text)]
    if bare and path.resolve() != (ROOT / ALGORITHMS).resolve():
        assert "algorithms.md" in text, f"{where}: bare § references without saying they are {ALGORITHMS}'s"
    have = _sections(ROOT / ALGORITHMS)
    absent = sorted({n for n in bare if n not in have})
    assert not absent, f"{where}: § {absent} are not sections of {ALGORITHMS}"


def test_the_check_sees_the_documents() -> None:
    names = {str(p.relative_to(ROOT)) for p in FILES}
    assert {"README.md", "missions/README.md", "docs/architecture.md", ALGORITHMS, "docs/mavlink.md"} <= names
    assert {"2.2", "3.5", "5.4", "9"} <= _sections(ROOT / ALGORITHMS)
